"""Checks a :class:`~cutlab.trial.TrialLog` must pass before the store keeps it.

Every failure is an :class:`~cutlab.errors.InputError` ``"{origin}: <reason>"`` with a one-line
reason (the store prints one per rejected file). A log that passes can be written by
:func:`cutlab.logs.trial_mcap.write_log`.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from cutlab.errors import InputError
from cutlab.logs import topics
from cutlab.paths import check_object_name
from cutlab.trial import ROLE_WIDTHS, Series, TrialLog, required_roles

#: Plausible mean sample rates of a recorded signal (Hz).
MIN_RATE_HZ = 1.0
#: The least a trial must hold to be cut into blocks by the default preprocessing (two blocks of
#: M = 10 at 100 Hz): a pose and a wrench of at least this many samples each, overlapping at least
#: this long. Said at ingest, not discovered by every later preprocessing (issue 32: a run with a
#: 2-row forces.txt was stored, and every version holding it failed to preprocess).
MIN_SAMPLES = 20
MIN_OVERLAP_S = 0.19  # (2 M - 1) / 100 Hz: the span of twenty grid samples
MAX_RATE_HZ = 20_000.0
#: Latest time a canonical log can hold: header stamps have int32 seconds.
_MAX_T_NS = (2**31 - 1) * 1_000_000_000
#: Physical bounds of each role's values (|value| at most), generous for any tabletop arm: finite
#: but absurd numbers (forces of 1e308 N) are refused at ingest, not met later by preprocessing.
#: Positions in m, quaternion components (recorders do not always normalise them), forces in N,
#: torques in N m, velocities in m/s and rad/s.
VALUE_BOUNDS: dict[str, tuple[float, ...]] = {
    "ee_pose": (100.0,) * 3 + (1e3,) * 4,
    "wrench": (1e5,) * 3 + (1e4,) * 3,
    "reference_force": (1e5,) * 3,
    "cmd_vel": (100.0,) * 3 + (1e3,) * 3,
    "desired_pose": (100.0,) * 3 + (1e3,) * 4,
}


#: Samples checked at a time: a long log's temporaries (|values|, masks) stay a few MB.
_BLOCK = 1 << 16


def _first(rows: int, bad_in: Any) -> int | None:
    """The first sample ``i`` for which ``bad_in(slice)`` (a bool mask of the slice's samples) is
    true, checking ``_BLOCK`` samples at a time; None when there is none."""
    for a in range(0, rows, _BLOCK):
        bad = np.flatnonzero(bad_in(slice(a, min(a + _BLOCK, rows))))
        if bad.size:
            return a + int(bad[0])
    return None


def _check_enough(origin: str, log: TrialLog) -> None:
    """At least :data:`MIN_SAMPLES` samples of each required role, the pose and the wrench
    overlapping for :data:`MIN_OVERLAP_S`."""
    for role in required_roles(log.metadata):
        n = len(log.series[role])
        if n < MIN_SAMPLES:
            raise InputError(f"{origin}: {role} has {n} samples; a trial needs at least {MIN_SAMPLES} of "
                             "each role (two blocks of the default preprocessing)")
    if "ee_pose" in log.series:
        p, w = log.series["ee_pose"].t_ns, log.series["wrench"].t_ns
        overlap = (min(int(p[-1]), int(w[-1])) - max(int(p[0]), int(w[0]))) * 1e-9
        if overlap < MIN_OVERLAP_S:
            raise InputError(f"{origin}: ee_pose and wrench overlap for {max(overlap, 0.0):.3f} s; a trial "
                             f"needs at least {MIN_OVERLAP_S:g} s of both (two blocks of the default "
                             "preprocessing)")


def _check_bounds(origin: str, role: str, values: np.ndarray) -> None:
    """Values within :data:`VALUE_BOUNDS` (first offending sample and column named)."""
    bounds = np.asarray(VALUE_BOUNDS[role])
    i = _first(len(values), lambda s: (np.abs(values[s]) > bounds).any(axis=1))
    if i is not None:
        j = int(np.flatnonzero(np.abs(values[i]) > bounds)[0])
        raise InputError(f"{origin}: '{role}' column {j} is {values[i, j]:.6g} at sample {i}, beyond the "
                         f"physical bound ±{bounds[j]:g} (cutlab.ingest.validate.VALUE_BOUNDS)")


def _check_series(origin: str, label: str, series: Any, widths: tuple[int, ...]) -> None:
    """One series: shape, width, samples, finite values, increasing times, rate."""
    if not isinstance(series, Series):
        raise InputError(f"{origin}: '{label}' is not a Series")
    t = np.asarray(series.t_ns)
    values = np.asarray(series.values)
    if t.ndim != 1 or not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"{origin}: timestamps of '{label}' are not a 1-D integer array")
    if not np.issubdtype(values.dtype, np.number):
        raise InputError(f"{origin}: values of '{label}' are not numbers ({values.dtype})")
    if values.ndim != 2 or values.shape[0] != t.shape[0]:
        raise InputError(
            f"{origin}: values of '{label}' have shape {values.shape} for {t.shape[0]} timestamps"
        )
    if values.shape[1] not in widths:
        expected = " or ".join(map(str, widths))
        raise InputError(f"{origin}: '{label}' has width {values.shape[1]}, expected {expected}")
    if len(t) < 2:
        raise InputError(f"{origin}: '{label}' has {len(t)} sample(s), at least 2 are needed")
    bad = _first(len(values), lambda s: ~np.isfinite(values[s]).all(axis=1))
    if bad is not None:
        raise InputError(f"{origin}: NaN or infinite value in '{label}' at sample {bad}")
    t = t.astype(np.int64, copy=False)
    bad = _first(len(t), lambda s: (t[s] < 0) | (t[s] > _MAX_T_NS))
    if bad is not None:
        raise InputError(f"{origin}: timestamp out of range in '{label}' at sample {bad}")
    # Sample i + 1 against sample i: blocks overlap by one sample.
    bad = _first(len(t) - 1, lambda s: t[s.start + 1 : s.stop + 1] <= t[s])
    if bad is not None:
        raise InputError(f"{origin}: timestamps not monotonic in '{label}' at sample {bad + 1}")
    rate = (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise InputError(
            f"{origin}: implausible rate {rate:.4g} Hz in '{label}' "
            f"(expected {MIN_RATE_HZ:g} Hz to {MAX_RATE_HZ / 1000:g} kHz)"
        )


def check_metadata(metadata: Any, origin: str) -> None:
    """Raise InputError unless ``metadata`` is a dict of str keys with JSON values (no NaN)."""
    if not isinstance(metadata, dict):
        raise InputError(f"{origin}: metadata is a {type(metadata).__name__}, not a mapping")
    for key, value in metadata.items():
        if not isinstance(key, str):
            raise InputError(f"{origin}: metadata key {key!r} is not a string")
        if key == topics.META_FORMAT_KEY:
            raise InputError(f"{origin}: metadata key {key!r} is reserved")
        try:
            json.dumps(value, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InputError(f"{origin}: metadata '{key}' is not JSON-serialisable: {exc}") from None
    _check_known_keys(metadata, origin)


#: What a trial's ``source`` may be: simulated on the rig, or recorded on a robot.
SOURCES = ("sim", "real")
#: Metadata keys the store and its commands read, and the JSON kind each must have.
_KINDS: dict[str, tuple[type, ...]] = {
    "object": (str,), "source": (str,), "provenance": (dict,), "controller": (dict,),
    "outcome": (dict,), "object_instance": (dict,), "rig": (dict,), "rates": (dict,),
}
_KIND_NAMES = {str: "a string", dict: "a table", bool: "true or false", int: "an integer"}


def _kind_error(origin: str, where: str, value: Any, want: str) -> InputError:
    shown = repr(value)[:60]
    return InputError(f"{origin}: metadata '{where}' is {type(value).__name__} {shown}, expected {want}")


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_known_keys(metadata: dict[str, Any], origin: str) -> None:
    """The keys cutlab reads have the kinds it reads them as (a crafted log whose ``controller``
    is a string is refused here, before anything is stored, not a crash later)."""
    for key, kinds in _KINDS.items():
        if key in metadata and not isinstance(metadata[key], kinds):
            raise _kind_error(origin, key, metadata[key], _KIND_NAMES[kinds[0]])
    if "object" in metadata:
        try:
            check_object_name(metadata["object"])
        except InputError as exc:
            raise InputError(f"{origin}: metadata 'object': {exc}") from None
    if "source" in metadata and metadata["source"] not in SOURCES:
        # A flipped byte ('sam') must not become a third kind of trial the filters never name.
        raise InputError(f"{origin}: metadata 'source' is {metadata['source']!r}, expected one of "
                         f"{', '.join(SOURCES)}")
    seed = metadata.get("seed")
    if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool)):
        raise _kind_error(origin, "seed", seed, "an integer")
    controller = metadata.get("controller") or {}
    if "name" in controller and not isinstance(controller["name"], str):
        raise _kind_error(origin, "controller.name", controller["name"], "a string")
    if "params" in controller and not isinstance(controller["params"], dict):
        raise _kind_error(origin, "controller.params", controller["params"], "a table")
    for key, value in (metadata.get("outcome") or {}).items():
        where = f"outcome.{key}"
        if key == "completed" and not isinstance(value, bool):
            raise _kind_error(origin, where, value, "true or false")
        if key in ("outcome", "object") and not isinstance(value, str):
            raise _kind_error(origin, where, value, "a string")
        numeric = key.endswith(("_s", "_mm", "_n", "_mm_s", "_ms", "_fraction"))
        if numeric and value is not None and not _number(value):
            raise _kind_error(origin, where, value, "a number")


def _check_attachments(attachments: Any, origin: str) -> None:
    if not isinstance(attachments, dict):
        raise InputError(f"{origin}: attachments are a {type(attachments).__name__}, not a mapping")
    for name, entry in attachments.items():
        if (
            not isinstance(name, str)
            or not name
            or not isinstance(entry, tuple)
            or len(entry) != 2
            or not isinstance(entry[0], str)
            or not isinstance(entry[1], bytes | bytearray | memoryview)
        ):
            raise InputError(f"{origin}: attachment {name!r} is not (media type, bytes)")


def validate_log(log: TrialLog, origin: str) -> None:
    """Check a log for the store.

    Args:
        log: the log to check.
        origin: how reasons name the input (a file name, a run id).

    Raises:
        InputError: ``"{origin}: <reason>"``: a required role is missing ("missing role
            'wrench'"), a role is unknown, a series has fewer than 2 samples, the wrong width,
            a NaN or infinite value, timestamps that are not strictly increasing or out of range,
            a mean rate outside 1 Hz .. 20 kHz, a sim/aux name that is not a topic-name token;
            or the metadata is not JSON-serialisable.
    """
    for role in required_roles(log.metadata):
        if role not in log.series:
            raise InputError(f"{origin}: missing role '{role}'")
    if log.force_only and "ee_pose" in log.series:
        raise InputError(f"{origin}: marked force-only (metadata pose = 'not recorded') but has an ee_pose")
    for role in log.series:
        if role not in ROLE_WIDTHS:
            raise InputError(f"{origin}: unknown role {role!r} (roles: {', '.join(ROLE_WIDTHS)})")
    for role in ROLE_WIDTHS:
        if role in log.series:
            _check_series(origin, role, log.series[role], (ROLE_WIDTHS[role],))
            _check_bounds(origin, role, np.asarray(log.series[role].values))
    for kind, named in (("sim", log.sim), ("aux", log.aux)):
        for name in sorted(named, key=str):
            if not isinstance(name, str) or not topics.SIM_NAME_RE.fullmatch(name):
                raise InputError(f"{origin}: {kind} series name {name!r} is not a valid topic name")
            _check_series(origin, f"{kind}/{name}", named[name], tuple(topics.SERIES_SCHEMAS))
    _check_enough(origin, log)
    check_metadata(log.metadata, origin)
    _check_attachments(log.attachments, origin)

