"""``calibration.json``: everything a calibration measured, typed (written by
:func:`cutlab.calibrate.run.calibrate`, read by its report, its TOML writers and ``cutlab objects show``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from cutlab.calibrate.spread import ParameterSpread
from cutlab.documents import Document

#: Median sim/real ratio per figure (descent_rate, peak_fz, peak_fy, y_amplitude).
Medians = dict[str, float]


@dataclass(frozen=True)
class RunRatios:
    """One run replayed: sim/real ratios of the four figures and the trace differences."""

    run: str
    object: str
    split: str  # fit | check
    descent_rate_ratio: float
    peak_fz_ratio: float
    peak_fy_ratio: float
    y_amplitude_ratio: float
    rms_fz_n: float
    rms_fy_n: float
    real_fy_asymmetry: float
    sim_fy_asymmetry: float
    real: dict[str, float]
    sim: dict[str, float]


@dataclass(frozen=True)
class RunGain:
    """The K_a a run was replayed with, and what identified it."""

    run: str
    object: str
    source: str  # identified | described
    k_a: float
    k_a_identified: float | None
    k_a_described: float | None
    r2: float
    tracking: float | None
    conflict: str | None


@dataclass(frozen=True)
class ClassResult:
    """One class of a calibration."""

    fit_runs: list[str]
    check_runs: list[str]
    skipped: list[str]
    median_ratio: Medians  # held-out runs, fitted (or the prior, check-only)
    median_ratio_fit: Medians | None = None
    median_ratio_prior: Medians | None = None  # held-out runs, literature prior
    multipliers: dict[str, float] | None = None  # of the class's own values
    toml: str | None = None


@dataclass(frozen=True)
class Transfer:
    """Leave-one-class-out: rig-wide factors fitted on ``fitted_on`` alone, checked on ``checked``
    (its literature prior, held-out runs)."""

    fitted_on: str
    checked: str
    rig_factors: dict[str, float]
    median_ratio: Medians


@dataclass(frozen=True)
class CalibrationDoc(Document):
    """``calibration.json`` in the report folder: everything a calibration measured."""

    FILE = "calibration.json"
    FORMAT = 1

    mode: str  # fit | check-only
    dataset: str
    seed: int
    gain: str
    fit_rig: bool
    classes: dict[str, ClassResult]
    runs: list[RunRatios]
    gains: list[RunGain]
    cutlab_version: str
    loss: float | None = None
    prior_loss: float | None = None
    evaluations: int | None = None
    rig_factors: dict[str, float] | None = None  # multipliers of RigConfig's values
    rig_values: dict[str, float] | None = None  # the resulting RigConfig values
    rig_bound: float | None = None  # each rig-wide factor's bound, a multiplier either way
    rig_toml: str | None = None
    spread: dict[str, ParameterSpread] = field(default_factory=dict)
    transfer: list[Transfer] = field(default_factory=list)
    report: str = ""
    format: int = FORMAT

    @property
    def conflicts(self) -> list[RunGain]:
        return [g for g in self.gains if g.conflict]
