"""Estimates: what an estimator returns, one row per input sample."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sideslip.errors import SideslipError
from sideslip.physics.wheels import WHEELS

if TYPE_CHECKING:
    import pandas as pd

#: Columns every estimates file has, in this order (SI units, radians).
ESTIMATE_COLUMNS: tuple[str, ...] = (
    "t", "beta", "beta_std", "vx", "vy", "yaw_rate",
    *(f"fy_{w}" for w in WHEELS), "fx_front",
    *(f"fz_{w}" for w in WHEELS),
    *(f"alpha_{w}" for w in WHEELS),
    *(f"mu_y_{w}" for w in WHEELS),
    "valid",
)

#: Columns an estimator may add: ``beta_kinematic`` when the log has position and heading,
#: standard deviations of other states, the axle forces and friction use with their standard
#: deviations (:mod:`sideslip.estimators.friction_use`), the normalised innovation squared, a
#: reason code.
OPTIONAL_COLUMNS: tuple[str, ...] = (
    "beta_kinematic", "beta_kinematic_valid", "vy_std", "yaw_rate_std", "vx_std",
    *(f"fy_{w}_std" for w in WHEELS), "fx_front_std",
    *(f"mu_y_{w}_std" for w in WHEELS), "fy_front", "fy_rear", "fy_front_std", "fy_rear_std",
    "mu_y_front", "mu_y_rear", "mu_y_front_std", "mu_y_rear_std", "nis", "reason",
)

#: Unit of each column, for files and plots.
ESTIMATE_UNITS: Mapping[str, str] = MappingProxyType({
    "t": "s", "beta": "rad", "beta_std": "rad", "vx": "m/s", "vy": "m/s", "yaw_rate": "rad/s",
    **{f"fy_{w}": "N" for w in WHEELS}, "fx_front": "N",
    **{f"fz_{w}": "N" for w in WHEELS},
    **{f"alpha_{w}": "rad" for w in WHEELS},
    **{f"mu_y_{w}": "-" for w in WHEELS},
    "valid": "-", "beta_kinematic": "rad", "beta_kinematic_valid": "-",
    "vy_std": "m/s", "yaw_rate_std": "rad/s", "vx_std": "m/s",
    **{f"fy_{w}_std": "N" for w in WHEELS}, "fx_front_std": "N",
    **{f"mu_y_{w}_std": "-" for w in WHEELS}, "fy_front": "N", "fy_rear": "N",
    "fy_front_std": "N", "fy_rear_std": "N", "mu_y_front": "-", "mu_y_rear": "-",
    "mu_y_front_std": "-", "mu_y_rear_std": "-", "nis": "-", "reason": "-",
})


@dataclass(frozen=True)
class Estimates:
    """Estimated states and derived quantities on the input's time base.

    Parameters
    ----------
    columns : mapping of str to array_like
        Every name of :data:`ESTIMATE_COLUMNS` (and any of :data:`OPTIONAL_COLUMNS`), each of
        shape (n,). ``valid`` is 1 where the estimate is trustworthy and 0 where it is not
        (low speed, start-up, ...).
    metadata : mapping
        At least ``method`` (e.g. ``"ekf"``) and ``vehicle``; JSON-able.
    extras : mapping of str to ndarray
        Arrays that do not fit one column: ``innovations`` (n, n_y), ``innovation_cov``
        (n, n_y, n_y), ``state`` (n, n_x), ``covariance`` (n, n_x, n_x). Not written to files.
    """

    columns: Mapping[str, NDArray[np.float64]]
    metadata: Mapping[str, Any] = field(default_factory=dict)
    extras: Mapping[str, NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [c for c in ESTIMATE_COLUMNS if c not in self.columns]
        if missing:
            raise SideslipError(f"estimates: missing column '{missing[0]}'")
        n = np.asarray(self.columns["t"]).shape[0]
        cols: dict[str, NDArray[np.float64]] = {}
        for name in (*ESTIMATE_COLUMNS, *(c for c in self.columns if c not in ESTIMATE_COLUMNS)):
            col = np.asarray(self.columns[name], dtype=float)
            if col.shape != (n,):
                raise SideslipError(f"estimates: column '{name}' has shape {col.shape}, "
                                    f"expected ({n},)")
            if col.flags.writeable:  # another Estimates' column is read-only already
                col.setflags(write=False)
            cols[name] = col
        object.__setattr__(self, "columns", MappingProxyType(cols))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        object.__setattr__(self, "extras", MappingProxyType(dict(self.extras)))

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        try:
            return self.columns[name]
        except KeyError:
            raise SideslipError(f"estimates: no column '{name}'") from None

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return int(self.columns["t"].shape[0])

    @property
    def t(self) -> NDArray[np.float64]:
        """Time [s]."""
        return self.columns["t"]

    @property
    def valid(self) -> NDArray[np.bool_]:
        """Boolean mask of trustworthy samples."""
        return self.columns["valid"] > 0.5

    def rows(self, start: int, stop: int, *, extras: bool = False) -> Estimates:
        """Samples ``start:stop`` as views of the columns (no copy); same metadata.

        Parameters
        ----------
        start, stop : int
            Row range, as for a slice.
        extras : bool
            Keep the extras' rows too (views); none by default.
        """
        sl = slice(start, stop)
        return Estimates(columns={k: v[sl] for k, v in self.columns.items()},
                         metadata=self.metadata,
                         extras={k: v[sl] for k, v in self.extras.items()} if extras else {})

    @classmethod
    def concatenate(cls, pieces: Sequence[Estimates], *, extras: bool = False) -> Estimates:
        """The pieces one after the other (metadata of the first).

        Parameters
        ----------
        pieces : sequence of Estimates
            At least one; every piece has the columns of the first.
        extras : bool
            Concatenate the extras too (every piece has those of the first); none by default.

        Raises
        ------
        SideslipError
            No pieces, or a piece whose columns differ from the first's.
        """
        if not pieces:
            raise SideslipError("estimates: nothing to concatenate")
        names = list(pieces[0].columns)
        for piece in pieces[1:]:
            if list(piece.columns) != names:
                raise SideslipError("estimates: pieces with different columns")
        more = {k: np.concatenate([p.extras[k] for p in pieces]) for k in pieces[0].extras} \
            if extras else {}
        return cls(columns={n: np.concatenate([p.columns[n] for p in pieces]) for n in names},
                   metadata=pieces[0].metadata, extras=more)

    def with_columns(self, columns: Mapping[str, ArrayLike]) -> Estimates:
        """A copy with columns added or replaced."""
        new = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
        return Estimates(columns={**self.columns, **new}, metadata=self.metadata,
                         extras=self.extras)

    def with_checked_columns(self, columns: Mapping[str, NDArray[np.float64]]) -> Estimates:
        """A copy with ``columns`` added, which the caller has checked (float arrays of this
        length, names not of :data:`ESTIMATE_COLUMNS`), without checking the others again:
        the one-row steps of :class:`sideslip.online.OnlineEstimator`, where
        :meth:`with_columns`, which checks every column again, costs more than the rest of
        the offsets' work."""
        for col in columns.values():
            col.setflags(write=False)
        new = object.__new__(Estimates)
        object.__setattr__(new, "columns", MappingProxyType({**self.columns, **columns}))
        object.__setattr__(new, "metadata", self.metadata)
        object.__setattr__(new, "extras", self.extras)
        return new

    def with_metadata(self, metadata: Mapping[str, Any]) -> Estimates:
        """The same columns and extras (shared: the columns are read-only, and checked when
        they were made) with ``metadata``."""
        new = object.__new__(Estimates)
        object.__setattr__(new, "columns", self.columns)
        object.__setattr__(new, "metadata", MappingProxyType(dict(metadata)))
        object.__setattr__(new, "extras", self.extras)
        return new

    def to_pandas(self) -> pd.DataFrame:
        """A DataFrame of the columns; metadata in ``DataFrame.attrs``."""
        import pandas as pd

        frame = pd.DataFrame(dict(self.columns))
        frame["valid"] = frame["valid"].astype(np.int8)
        frame.attrs["metadata"] = dict(self.metadata)
        return frame

    @classmethod
    def from_pandas(cls, frame: pd.DataFrame, *, source: str = "estimates",
                    metadata: Mapping[str, Any] | None = None) -> Estimates:
        """Read back a frame written by :meth:`to_pandas`; names the file on a missing column."""
        missing = [c for c in ESTIMATE_COLUMNS if c not in frame.columns]
        if missing:
            raise SideslipError(f"{source}: not an estimates file, missing column '{missing[0]}'")
        cols = {str(c): frame[c].to_numpy(dtype=float) for c in frame.columns}
        return cls(columns=cols, metadata={**frame.attrs.get("metadata", {}), **(metadata or {})})
