"""Many logs at once on Dask: ``sideslip batch`` and :func:`sideslip.batch`.

=====================  ======================================================================
:mod:`.logs`           which logs a batch takes (glob patterns, rosbag2 folders) and where
                       each one's result goes
:mod:`.manifest`       what made a result (log, vehicle, map, method): a re-run skips the logs
                       whose result is complete and still matches
:mod:`.task`           one log, on a worker: read, estimate, write, summarise; never raises
:mod:`.batch_run`      the client side: the cluster, one task per log, the summary table
:mod:`.campaign`       a Monte Carlo campaign: maneuvers x vehicles x truths x sensors x seeds,
                       simulated and estimated, one tidy table (``sideslip campaign``)
=====================  ======================================================================

Dask (``pip install "sideslip[dask]"``) is imported only by :mod:`.batch_run`, when a batch runs.
"""

from sideslip.scale.batch_run import batch
from sideslip.scale.campaign import campaign

__all__ = ["batch", "campaign"]
