"""Edge adapters: files in, Recording out; Estimates in, files out (and back in)."""

from sideslip.io.channel_map import ChannelMap, load_channel_map
from sideslip.io.reader import read
from sideslip.io.tables import read_recording, write_estimates, write_recording
from sideslip.io.writers import (
    EstimatesWriter,
    read_estimates,
    read_estimates_mcap,
    read_estimates_mf4,
    save_estimates,
)

__all__ = [
    "ChannelMap",
    "EstimatesWriter",
    "load_channel_map",
    "read",
    "read_estimates",
    "read_estimates_mcap",
    "read_estimates_mf4",
    "read_recording",
    "save_estimates",
    "write_estimates",
    "write_recording",
]
