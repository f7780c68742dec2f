"""Property: corrupted or truncated logs never crash ingest and never leave a partial trial."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cutlab.ingest.run import KIND_MCAP, IngestOptions, ingest_one
from cutlab.logs.trial_mcap import read_log
from cutlab.paths import Home
from cutlab.store.trials import TrialStore, sha256_file
from tests.store.fixtures import foreign_mcap, sim_trial, store_state

_CACHE: dict[str, bytes] = {}


def _originals() -> dict[str, bytes]:
    if not _CACHE:
        with tempfile.TemporaryDirectory() as d:
            _CACHE["cutlab"] = sim_trial(Path(d) / "a.mcap", time_limit=1.0).read_bytes()
            _CACHE["foreign"] = foreign_mcap(Path(d) / "b.mcap", n=120).read_bytes()
    return _CACHE


mutation = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0), st.just(0)),
    st.tuples(st.just("flip"), st.floats(0.0, 1.0), st.integers(1, 255)),
    st.tuples(st.just("zero"), st.floats(0.0, 1.0), st.integers(1, 64)),
)


def _mutate(data: bytes, ops) -> bytes:
    buf = bytearray(data)
    for kind, where, arg in ops:
        at = min(int(where * len(buf)), max(len(buf) - 1, 0))
        if kind == "truncate":
            buf = buf[:at]
        elif kind == "flip" and buf:
            buf[at] ^= arg
        elif kind == "zero":
            buf[at:at + arg] = bytes(len(buf[at:at + arg]))
    return bytes(buf)


@pytest.mark.parametrize("source", ["cutlab", "foreign"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=st.lists(mutation, min_size=1, max_size=3))
def test_corrupted_log_is_rejected_or_stored_whole(source, ops):
    data = _mutate(_originals()[source], ops)
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "input.mcap"
        src.write_bytes(data)
        home = Path(d) / "home"
        with TrialStore(Home(home)) as store:
            result = ingest_one(store, src, KIND_MCAP, IngestOptions(object_name="potato"))
        rows, files = store_state(home)
        assert result.status in ("added", "rejected")
        if result.status == "rejected":
            assert result.reason and rows == [] and files == []
        else:  # a mutation the format tolerates (e.g. inside a CRC-less index): a whole trial
            path = Home(home).trial_path(result.trial_id)
            assert sha256_file(path) == result.trial_id and len(rows) == 1
            log = read_log(path)
            assert len(log.series["wrench"]) > 1
        assert not list((home / "datasets" / "trials" / ".tmp").glob("*.part"))
