"""Data-collection campaigns on the rig, as the paper collected its training set.

Each trial runs the fixed-trajectory admittance controller with gains and trajectory drawn from
operator-like ranges (defaults: the real runs' ``descriptions.csv``), one canonical MCAP per trial.
A trial's seed and parameters depend only on (campaign seed, object, index), so a campaign is
resumable and extensible: run again with the same arguments, it finishes the missing trials only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from cutlab import __version__
from cutlab.atomic import one_writer, remove_dead_temporaries, write_bytes_atomic
from cutlab.config import ConfigError, parse_value
from cutlab.documents import Document
from cutlab.errors import InputError
from cutlab.parallel import Backend, run_unordered
from cutlab.progress import Progress, tell
from cutlab.rig.config import RigConfig, rig_config
from cutlab.rig.objects import ObjectClass


@dataclass(frozen=True)
class ParameterRanges:
    """Ranges of the data-collection controller's parameters (drawn per trial).

    From ../shared/real-cutting/descriptions.csv: K_a 0.001-0.01 m/(s N) (drawn log-uniform, as
    operators chose decades), strokes of 2-4 s, sawing ranges of 3-5 cm, Z decrements of 1-2 cm
    per stroke. K_p and F_d were not recorded there; the logged reference forces identify
    K_p = 1 1/s and F_d = 0 in every run, so the default ranges stay near them (K_p 0.5-2 1/s,
    F_d,z 0-2 N) to cover a few more interaction modes than the real operator used.
    """

    k_a: tuple[float, float] = (0.001, 0.01)
    stroke_duration: tuple[float, float] = (2.0, 4.0)
    sawing_range: tuple[float, float] = (0.03, 0.05)
    z_decrement: tuple[float, float] = (0.01, 0.02)
    kp: tuple[float, float] = (0.5, 2.0)
    fd_z: tuple[float, float] = (0.0, 2.0)
    stepped_fraction: float = 0.5  # share of trials with a stepped (not steady) descent

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            key = f"collect.range.{f.name}"
            if f.name == "stepped_fraction":
                if not 0.0 <= value <= 1.0:
                    raise ConfigError(key, f" = {value}: must be within [0, 1]")
                continue
            lo, hi = value
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ConfigError(key, f" = {lo}:{hi}: expected LO:HI with LO <= HI")
            if f.name in _POSITIVE and lo <= 0.0:
                raise ConfigError(key, f" = {lo}:{hi}: must be positive")
            if lo < 0.0:
                raise ConfigError(key, f" = {lo}:{hi}: must be >= 0")

    def with_overrides(self, table: dict[str, Any]) -> ParameterRanges:
        """These ranges with ``table``'s: ``NAME = VALUE`` fixes a parameter (every trial gets VALUE),
        ``NAME = "LO:HI"`` or ``[LO, HI]`` ranges it (keys: the field names). The other parameters'
        draws stay the same per trial seed: a fixed value is still drawn, from a range of width 0."""
        names = {f.name for f in fields(self)}
        out: dict[str, Any] = {}
        for name, value in table.items():
            key = f"collect.range.{name}"
            if name not in names:
                raise ConfigError(key, f": unknown (known: {', '.join(sorted(names))})")
            out[name] = _range_value(key, value, name == "stepped_fraction")
        return replace(self, **out)


#: Ranges that must stay above zero (log-uniform draws, or a gain).
_POSITIVE = ("k_a", "kp", "stroke_duration", "sawing_range", "z_decrement")


def _range_value(key: str, value: Any, scalar: bool) -> Any:
    if scalar:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(key, f" = {value!r}: expected a number")
        return float(value)
    if isinstance(value, bool):
        raise ConfigError(key, f" = {value!r}: expected VALUE, LO:HI or [LO, HI]")
    if isinstance(value, int | float):
        return (float(value), float(value))
    if isinstance(value, str) and ":" in value:
        parts = value.split(":")
    elif isinstance(value, list | tuple):
        parts = list(value)
    else:
        raise ConfigError(key, f" = {value!r}: expected VALUE, LO:HI or [LO, HI]")
    try:
        lo, hi = (float(x) for x in parts)
    except (TypeError, ValueError):
        raise ConfigError(key, f" = {value!r}: expected VALUE, LO:HI or [LO, HI]") from None
    return (lo, hi)


@dataclass(frozen=True)
class CollectConfig:
    objects: tuple[str, ...]
    trials_per_object: int
    seed: int
    out: Path
    backend: Backend = field(default_factory=Backend)
    ranges: ParameterRanges = field(default_factory=ParameterRanges)
    # "fixed": the paper's fixed-trajectory controller with drawn gains; "reference": bounded random
    # reference forces through the admittance law (cutlab.rig.exploration), K_a drawn from ranges.
    policy: str = "fixed"
    rig: RigConfig = field(default_factory=RigConfig)
    objects_files: tuple[str, ...] = ()


@dataclass(frozen=True)
class CollectDoc(Document):
    """``collect.json``: what a collection folder holds (seed, ranges, rig), so that it is never mixed
    with another collection."""

    FILE = "collect.json"

    seed: int
    ranges: ParameterRanges
    cutlab_version: str
    rig: RigConfig | None = None
    policy: str = "fixed"
    # Written by cutlab before typed configs: the rig as KEY=VALUE strings.
    rig_overrides: dict[str, str] | None = None

    def rig_config(self) -> RigConfig:
        if self.rig is not None:
            return self.rig
        return rig_config({k: parse_value(v) for k, v in (self.rig_overrides or {}).items()})


@dataclass(frozen=True)
class CollectedTrial:
    file: str
    object: str
    seed: int
    outcome: str
    cutting_rate_mm_s: float


@dataclass(frozen=True)
class CollectResult:
    out: Path
    planned: int
    ran: int
    skipped: int
    completed: int
    trials: tuple[CollectedTrial, ...]


@dataclass(frozen=True)
class TrialSpec:
    """One planned trial: where it goes and what it runs."""

    object: str
    index: int
    seed: int
    params: dict[str, Any]
    policy: str = "fixed"

    @property
    def file_name(self) -> str:
        return f"{self.object}-{self.index:04d}.mcap"


def draw_params(ranges: ParameterRanges, rng: np.random.Generator) -> dict[str, Any]:
    """Controller parameters of one trial (``FixedTrajectoryConfig`` fields)."""
    lo, hi = ranges.k_a
    u = rng.uniform(math.log(lo), math.log(hi))
    k_a = lo if lo == hi else float(math.exp(u))  # a fixed gain is exactly its value
    return {
        "k_a": k_a,
        "kp_y": float(rng.uniform(*ranges.kp)),
        "kp_z": float(rng.uniform(*ranges.kp)),
        "fd_z": float(rng.uniform(*ranges.fd_z)),
        "sawing_range": float(rng.uniform(*ranges.sawing_range)),
        "stroke_duration": float(rng.uniform(*ranges.stroke_duration)),
        "z_decrement": float(rng.uniform(*ranges.z_decrement)),
        "descent": "stepped" if rng.uniform() < ranges.stepped_fraction else "steady",
    }


POLICIES = ("fixed", "reference")


def draw_reference_params(ranges: ParameterRanges, rng: np.random.Generator) -> dict[str, Any]:
    """Parameters of one reference-force trial (``ReferenceForceConfig`` fields): K_a drawn as for
    the fixed policy (so ``--range k_a=...`` means the same), and the sequence's seed."""
    k_a = draw_params(ranges, rng)["k_a"]
    return {"k_a": k_a, "seed": int(rng.integers(2**31))}


def plan(config: CollectConfig) -> list[TrialSpec]:
    """Every trial of the campaign; trial ``i`` of an object is the same whatever N is."""
    specs = []
    for obj in config.objects:
        obj_key = int.from_bytes(obj.encode()[:8].ljust(8, b"\0"), "little")
        for i in range(config.trials_per_object):
            ss = np.random.SeedSequence([config.seed, obj_key, i])
            trial_seed = int(ss.generate_state(1, dtype=np.uint32)[0])
            rng = np.random.default_rng(ss.spawn(1)[0])
            params = (draw_params(config.ranges, rng) if config.policy == "fixed"
                      else draw_reference_params(config.ranges, rng))
            specs.append(TrialSpec(obj, i, trial_seed, params, config.policy))
    return specs


def _check_folder(config: CollectConfig) -> None:
    """An out folder belongs to one collection (seed, ranges, rig): refuse to mix another in."""
    mine = CollectDoc(seed=config.seed, ranges=config.ranges, cutlab_version=__version__, rig=config.rig,
                      policy=config.policy)
    if CollectDoc.exists_in(config.out):
        theirs = CollectDoc.load(config.out)
        for key, a, b in (("seed", theirs.seed, mine.seed), ("ranges", theirs.ranges, mine.ranges),
                          ("rig", theirs.rig_config(), mine.rig), ("policy", theirs.policy, mine.policy)):
            if a != b:
                raise ConfigError("collect.out", f" = {config.out}: holds a collection with another {key}; "
                                  "collect into another folder")
        return
    mine.save(config.out)


def _done(path: Path, spec: TrialSpec) -> bool:
    """A trial is done when its log exists, reads, and is this spec's trial."""
    from cutlab.logs.trial_mcap import read_info

    if not path.exists():
        return False
    try:
        info = read_info(path)
    except InputError:
        return False  # cannot happen for our atomic writes; redo it rather than trust it
    params = info.controller_params
    return info.seed == spec.seed and all(params.get(k) == v for k, v in spec.params.items())


@dataclass(frozen=True)
class _Shared:
    """What every collection trial shares: the rig and the object classes (parsed on the driver,
    so workers on other machines need no object files)."""

    rig: RigConfig
    classes: dict[str, ObjectClass]


def _run_spec(spec: TrialSpec, shared: _Shared) -> tuple[dict[str, Any], bytes]:
    """Worker: run one trial; its outcome and its log's bytes (the driver writes the log)."""
    from cutlab.logs.trial_mcap import encode_trial
    from cutlab.rig.controllers import FixedTrajectoryConfig, FixedTrajectoryController
    from cutlab.rig.exploration import ReferenceForceConfig, ReferenceForceController
    from cutlab.rig.runner import run_trial

    controller = (FixedTrajectoryController(FixedTrajectoryConfig(**spec.params)) if spec.policy == "fixed"
                  else ReferenceForceController(ReferenceForceConfig(**spec.params)))
    res = run_trial(shared.classes[spec.object], controller, spec.seed, shared.rig)
    return {"file": spec.file_name, **res.outcome.to_dict()}, encode_trial(res.record, res.mjcf)


def collect(config: CollectConfig, progress: Progress | None = None) -> CollectResult:
    """Run the campaign's missing trials in worker processes; ``progress("collect", done, total)``
    at the start and after each trial."""
    from cutlab.rig.objects import get_object

    if config.policy not in POLICIES:
        raise ConfigError("collect.policy", f" = {config.policy!r}: not one of {', '.join(POLICIES)}")
    if config.trials_per_object < 1:
        raise ConfigError("collect.trials_per_object", f" = {config.trials_per_object}: must be at least 1")
    if not 0 <= config.seed < 2**32:  # numpy's seeds
        raise ConfigError("collect.seed", f" = {config.seed}: must be from 0 to 2**32 - 1")
    if not config.objects:
        raise ConfigError("collect.objects", ": name at least one object class")
    # Unknown names fail before any work.
    classes = {name: get_object(name, config.objects_files) for name in config.objects}
    _ = config.rig.substeps
    try:
        config.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # /proc/x, a file in the way, a read-only disk
        raise ConfigError("collect.out", f" = {config.out}: cannot make the folder ({exc.strerror})") \
            from None
    with one_writer(config.out, "this collection"):  # one collect per folder (issue 32)
        return _collect(config, classes, progress)


def _collect(config: CollectConfig, classes: dict[str, Any], progress: Progress | None) -> CollectResult:
    """:func:`collect` once it holds the folder."""
    remove_dead_temporaries(config.out)  # what a killed collect left half-written (issue 32)
    _check_folder(config)
    specs = plan(config)
    todo = [s for s in specs if not _done(config.out / s.file_name, s)]
    skipped = len(specs) - len(todo)
    total = len(specs)
    tell(progress, "collect", skipped, total)
    outcomes: list[dict[str, Any]] = []
    for i, (outcome, log) in run_unordered(_run_spec, todo, config.backend,
                                           _Shared(config.rig, classes)):
        write_bytes_atomic(config.out / todo[i].file_name, log)
        outcomes.append(outcome)
        tell(progress, "collect", skipped + len(outcomes), total)
    outcomes.sort(key=lambda o: o["file"])
    return CollectResult(out=config.out, planned=total, ran=len(outcomes), skipped=skipped,
                         completed=sum(bool(o["completed"]) for o in outcomes),
                         trials=tuple(CollectedTrial(o["file"], o["object"], int(o["seed"]), o["outcome"],
                                                     float(o["cutting_rate_mm_s"])) for o in outcomes))
