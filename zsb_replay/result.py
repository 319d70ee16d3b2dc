"""The result of one replay: the aligned table, the estimates and the run's metadata.

Its own module, below the pipeline that makes it and the writers and reports that consume it,
so those layers never import the pipeline (docs/architecture.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from . import __version__
from .align import AlignedFlight
from .config import Config
from .filter import RowEstimates, SmootherOutput, ZsbOutput, ZsbParams
from .filter.tune import TuneResult
from .schema import I64, SourceInfo

__all__ = ["ReplayResult", "RowSource"]

#: The per-row estimates of rows ``start:stop``: ``(start, stop) -> (the ZSB's rows, the
#: other estimators' rows by name)``. Made by the pipeline from the per-fix estimates.
RowSource = Callable[[int, int], tuple[RowEstimates, dict[str, RowEstimates]]]


@dataclass
class ReplayResult:
    """Everything one replay produced.

    Attributes:
        flight: The aligned baro/GPS table.
        source: Where the data came from, channels, reader diagnostics.
        config: The effective configuration.
        params: The filter parameters derived from it.
        zsb: The filter's per-fix outputs.
        row_source: Computes the per-row estimates of any slice of rows from the per-fix
            ones (:meth:`rows_between`); the result holds no per-row estimate itself, so
            its memory follows the fixes (the Parquet writer asks for one row group at a
            time).
        smoother: The forward-backward smoother's per-fix output (``smooth=True``).
        estimator_names: The per-row estimators beside the ZSB, in column order:
            ``smooth``, ``kf2``, ``kf2_smooth``, ``imm`` (those that were run).
        warnings: Every warning of the run (reader, alignment, tuning, filter), one line each.
        timings_s: Wall time of each stage (s).
        kernel: The form of the ZSB loop that ran: ``"compiled"`` or ``"numpy"``.
        gps_share_loglik: For ``gps_correlated_share = "auto"``: the log-likelihood of each
            candidate share (the chosen one is ``params.gps_share``); empty otherwise.
        tuning: What tuning found (``[tune] enabled``), else None.
        validation: The outage validation table (``run --validate``), else None.
    """

    flight: AlignedFlight
    source: SourceInfo
    config: Config
    params: ZsbParams
    zsb: ZsbOutput
    row_source: RowSource
    smoother: SmootherOutput | None = None
    estimator_names: tuple[str, ...] = ()
    warnings: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    kernel: str = "numpy"
    gps_share_loglik: dict[float, float] = field(default_factory=dict)
    tuning: TuneResult | None = None
    validation: dict[str, Any] | None = None

    def rows_between(self, start: int, stop: int) -> tuple[RowEstimates, dict[str, RowEstimates]]:
        """The per-row estimates of rows ``start:stop`` (the ZSB's, the others' by name)."""
        return self.row_source(start, stop)

    @cached_property
    def rows(self) -> RowEstimates:
        """The ZSB's per-row estimates of every row (computed on first use, then kept)."""
        return self._all_rows[0]

    @cached_property
    def estimators(self) -> dict[str, RowEstimates]:
        """Every row's estimates of the other estimators, by name (on first use, then kept)."""
        return self._all_rows[1]

    @cached_property
    def _all_rows(self) -> tuple[RowEstimates, dict[str, RowEstimates]]:
        return self.row_source(0, self.flight.n_rows)

    def row_fix_between(self, start: int, stop: int) -> I64:
        """For rows ``start:stop``, the index of the last fix attached to each, or -1."""
        f = self.flight
        lo, hi = (int(i) for i in np.searchsorted(f.fix_row, [start, stop]))
        out = np.full(stop - start, -1, dtype=np.int64)
        attached = f.fix_row[lo:hi]
        if attached.size:
            last = np.ones(attached.size, dtype=bool)
            last[:-1] = attached[1:] != attached[:-1]
            out[attached[last] - start] = lo + np.flatnonzero(last)
        return out

    @property
    def row_fix(self) -> I64:
        """Per row, the index of the last fix attached to it, or -1."""
        f = self.flight
        out = np.full(f.n_rows, -1, dtype=np.int64)
        if f.n_fixes:
            last = np.ones(f.n_fixes, dtype=bool)
            last[:-1] = f.fix_row[1:] != f.fix_row[:-1]
            out[f.fix_row[last]] = np.flatnonzero(last)
        return out

    def counts(self) -> dict[str, Any]:
        """Reader and alignment counts, merged."""
        merged: dict[str, Any] = dict(self.source.counts)
        merged.update(self.flight.counts)
        return merged

    def final_estimates(self) -> dict[str, float]:
        """The estimates after the last fix: a, b and their 1-sigma."""
        z = self.zsb
        return {
            "a": float(z.a[-1]),
            "a_std": float(np.sqrt(max(z.a_var[-1], 0.0))),
            "b_m": float(z.b_m[-1]),
            "b_std_m": float(np.sqrt(max(z.p_b_m2[-1], 0.0))),
        }

    def metadata(self) -> dict[str, Any]:
        """The JSON object stored under the Parquet metadata key ``zsb_replay``."""
        return {
            "tool": "zsb-replay",
            "version": __version__,
            "config": self.config.to_dict(),
            "hypothesis_grid": [float(a) for a in self.params.a_grid],
            "h0_m": self.flight.h0_m,
            "baro_relative": self.flight.baro_relative,
            "baro_datum_m": self.flight.baro_datum_m,
            "source": self.source.to_dict(),
            "counts": self.counts(),
            "final": self.final_estimates(),
            "estimators": ["zsb", *self.estimator_names],
            "kernel": self.kernel,
            "filter": {
                "form": self.params.form,
                "nodes": self.params.m,
                "gps_correlated_share": self.params.gps_share,
                "gps_tau_s": self.params.gps_tau_s,
                "gps_share_loglik": {f"{k:g}": v for k, v in self.gps_share_loglik.items()},
                "loglik": (None if self.zsb.loglik is None else float(np.nansum(self.zsb.loglik))),
            },
            "warnings": list(self.warnings),
            "completeness": self.source.completeness,
            "tuning": None if self.tuning is None else self.tuning.to_dict(),
            "validation": self.validation,
        }
