"""Bad values over every command and option family, generated from the typed configs: each exits 2
with a message naming the field (or flag) and never a traceback (issue 16)."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from typer.testing import CliRunner

from cutlab.cli import app
from cutlab.rig.config import _POSITIVE, RIG_RANGES

runner = CliRunner()


def _bad_values(key: str) -> list[str]:
    lo, hi = RIG_RANGES[key]
    below = "0" if key in _POSITIVE and lo == 0 else repr(lo - abs(lo) - 1)
    return ["nan", "inf", "-inf", below, repr(hi * 10 + 1), '"text"']


RIG_CASES = [(key, value) for key in RIG_RANGES for value in _bad_values(key)]
MPC_CASES = [("samples", "1"), ("samples", '"abc"'), ("force_bound", "-1"), ("k_a", "nan"),
             ("saw_candidates", "1.5"), ("touch_force", "-0.1"), ("escape_period", "0"),
             ("horizon_blocks", "-2"), ("optimizer", '"magic"'), ("stall_window", "inf"), ("bogus", "1"),
             ("optimizer.saw_fraction", "1.5"), ("optimizer.iterations", "4"), ("optimizer.name", '"magic"')]
RANGE_CASES = [("k_a", "0"), ("k_a", '"0.01:0.001"'), ("kp", "[1]"), ("stepped_fraction", "2"),
               ("stroke", "1"), ("sawing_range", "-1"), ("fd_z", "nan")]
COLLECT = ["collect", "--objects", "cake", "--trials-per-object", "1", "--out", "o"]
OPTION_CASES = [  # (command args, text the message must hold)
    (["collect", "--objects", "cake", "--trials-per-object", "0", "--out", "o"], "trials_per_object"),
    (["collect", "--objects", "durian", "--trials-per-object", "1", "--out", "o"], "durian"),
    ([*COLLECT, "--backend", "dask"], "--backend"),
    ([*COLLECT, "--address", "auto"], "--address"),
    ([*COLLECT, "--workers", "-1"], "--workers"),
    ([*COLLECT, "--policy", "x"], "--policy"),
    (["eval", "--run", "nope", "--tuning-candidates", "0"], "--tuning-candidates"),
    (["eval", "--run", "nope", "--tuning-seeds", "0"], "--tuning-seeds"),
    (["eval", "--run", "nope", "--tuning-method", "grid"], "--tuning-method"),
    (["eval", "--run", "nope", "--tuning-eta", "1"], "--tuning-eta"),
    (["eval", "--run", "nope", "--controllers", "pid"], "pid"),
    (["eval", "--run", "nope"], "no such run"),
    (["improve", "--run", "nope", "--rounds", "0"], "--rounds"),
    (["view", str(Path(__file__)), "--save", "no/such/dir/x.rrd"], "no folder"),
    (["trials", "list"], "no trial store here"),
    (["trials", "show", "abcdef"], "no trial store here"),
    (["trials", "verify"], "no trial store here"),
    (["dataset", "list"], "no trial store here"),
    (["dataset", "show", "d"], "no trial store here"),
    (["eval", "--run", "nope", "--mpc", "samples=100000000000"], "mpc.samples"),
    (["eval", "--run", "nope", "--mpc", "horizon_blocks=100000000"], "mpc.horizon_blocks"),
    (["improve", "--run", "nope"], "no such run"),
    (["ingest", "x.mcap", "--tf", "base"], "--tf"),
    (["ingest", "x.mcap", "--tf", "base:base"], "--tf"),
    (["ingest", "x.mcap", "--aux", "gripper"], "--aux"),
]


def _check(args: list[str], needle: str, home) -> None:
    fresh = not Path(home).exists() or not any(Path(home).iterdir())
    res = runner.invoke(app, ["--home", str(home), *args])
    if fresh:  # a refused command leaves an empty home empty: no store made on the way
        assert not (Path(home) / "datasets").exists(), f"{args}: made a store"
    shown = " ".join(repr(a) for a in args)
    assert res.exit_code == 2, f"{shown}: exit {res.exit_code}\n{res.output[-800:]}"
    assert "Traceback" not in res.output, f"{shown}: a traceback\n{res.output[-800:]}"
    assert "error:" in res.output and needle in res.output, f"{shown}: {res.output[-400:]}"


@pytest.mark.parametrize(("key", "value"), RIG_CASES, ids=[f"{k}={v}" for k, v in RIG_CASES])
def test_rig_values_out_of_range(key, value, tmp_path):
    _check(["rig", "run", "--object", "cake", "--param", f"{key}={value}"], f"rig.{key}", tmp_path)


@pytest.mark.parametrize(("command", "key", "value"),
                         [(c, k, v) for c, (k, v) in itertools.product(("collect", "eval"), RIG_CASES[::5])])
def test_rig_values_reach_every_command_that_takes_them(command, key, value, tmp_path):
    head = COLLECT if command == "collect" else ["eval", "--run", "nope"]
    _check([*head, "--param", f"{key}={value}"], f"rig.{key}", tmp_path)


@pytest.mark.parametrize(("key", "value"), MPC_CASES, ids=[f"{k}={v}" for k, v in MPC_CASES])
def test_mpc_values(key, value, tmp_path):
    _check(["eval", "--run", "nope", "--mpc", f"{key}={value}"], "mpc", tmp_path)


@pytest.mark.parametrize(("key", "value"), RANGE_CASES, ids=[f"{k}={v}" for k, v in RANGE_CASES])
def test_collect_ranges(key, value, tmp_path):
    _check([*COLLECT, "--range", f"{key}={value}"], f"collect.range.{key}", tmp_path)


@pytest.mark.parametrize(("args", "needle"), OPTION_CASES, ids=[" ".join(a)[:50] for a, _ in OPTION_CASES])
def test_options(args, needle, tmp_path):
    _check(args, needle, tmp_path)


#: Options of commands that need a store (run in a home that has one).
STORE_CASES = [
    (["dataset", "create", "nl\n"], "lowercase"),
    (["train", "--dataset", "nope@v1"], "does not exist"),
    (["preprocess", "d@v1", "--seed", "-1"], "--seed"),
    (["preprocess", "d@v1", "--block-size", "0"], "--block-size"),
    (["preprocess", "d@v1", "--rate", "nan"], "--rate"),
]

TRAIN_CASES = [("train", "lr", "1e308"), ("train", "lr", "inf"), ("train", "lr", "0"),
               ("train", "seed", "1e20"), ("train", "seed", "-1"), ("train", "horizon", "100000"),
               ("train", "ae_epochs", "0"),
               ("model", "encoder_hidden", "1000000000"), ("model", "rnn_layers", "100000"),
               ("model", "latent_dim", "0"), ("model", "rnn_cell", '"tcn"')]


@pytest.fixture(scope="module")
def blocks_home(tmp_path_factory):
    """A home with a small preprocessed dataset d@v1 (three short cake trials)."""
    from tests.store.fixtures import sim_trial

    tmp = tmp_path_factory.mktemp("blocks")
    logs = [sim_trial(tmp / f"c{s}.mcap", "cake", s, time_limit=2.0) for s in range(3)]
    home = tmp / "home"
    for args in (["ingest", *map(str, logs)], ["dataset", "create", "d"], ["preprocess", "d@v1"]):
        assert runner.invoke(app, ["--home", str(home), *args]).exit_code == 0
    return home


@pytest.mark.parametrize(("table", "key", "value"), TRAIN_CASES,
                         ids=[f"{t}.{k}={v}" for t, k, v in TRAIN_CASES])
def test_train_config_values(table, key, value, blocks_home, tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(f"[{table}]\n{key} = {value}\n")
    _check(["train", "--dataset", "d@v1", "--config", str(cfg)], f"{table}.{key}", blocks_home)
    assert not (blocks_home / "runs").exists() or not list((blocks_home / "runs").iterdir())


@pytest.mark.parametrize(("args", "needle"), STORE_CASES, ids=[" ".join(a)[:50] for a, _ in STORE_CASES])
def test_options_of_commands_on_a_store(args, needle, blocks_home):
    _check(args, needle, blocks_home)


# -- every file option, given a hostile file -------------------------------------------------------

#: File contents no option may answer with a traceback: nesting deep enough to exhaust Python's
#: recursion in TOML and JSON parsers, bytes that are no text, a zip header with nothing behind it.
HOSTILE_FILES = {
    "deep.toml": "a = " + "[" * 50_000 + "]" * 50_000 + "\n",
    "deep.json": "[" * 50_000 + "]" * 50_000,
    "deep-table.json": '{"a": ' * 50_000 + "1" + "}" * 50_000,
    "binary.toml": bytes(range(256)) * 4,
    "zip.npz": b"PK\x03\x04" + bytes(60),
}
#: (command with FILE for the file, needs a store, which hostile files) per file option.
FILE_OPTIONS = [
    (["objects", "list", "--objects-file", "FILE"], False, ("deep.toml", "binary.toml")),
    (["rig", "run", "--object", "cake", "--objects-file", "FILE"], False, ("deep.toml", "binary.toml")),
    ([*COLLECT, "--objects-file", "FILE"], False, ("deep.toml", "binary.toml")),
    (["eval", "--run", "nope", "--objects-file", "FILE"], False, ("deep.toml", "binary.toml")),
    (["eval", "--run", "nope", "--mpc-config", "FILE"], False, ("deep.toml", "deep-table.json",
                                                                "binary.toml")),
    (["ingest", "FILE", "--topic-map", "FILE"], False, ("deep.toml", "deep.json", "binary.toml")),
    (["ingest", "FILE", "--descriptions", "FILE"], False, ("deep.json", "binary.toml")),
    (["train", "--dataset", "d@v1", "--config", "FILE"], True, ("deep.toml", "deep-table.json",
                                                                "binary.toml")),
    (["preprocess", "d@v1", "--split-file", "FILE"], True, ("deep.json", "deep-table.json",
                                                          "binary.toml")),
    (["calibrate", "--dataset", "d@v1", "--object", "cake", "--objects-file", "FILE"], True,
     ("deep.toml", "binary.toml")),
    (["view", "TRIAL", "--sidecar", "FILE", "--save", "x.rrd"], True, ("zip.npz", "binary.toml")),
]
FILE_CASES = [(args, store, name) for args, store, names in FILE_OPTIONS for name in names]
#: Places that are not folders where a folder is wanted.
PLACE_CASES = [
    (["--home", "/dev/null", "trials", "list"], "--home"),
    (["--home", "/dev/null", "ingest", "x.mcap"], "--home"),
    (["--home", "/dev/null", "eval", "--run", "r"], "--home"),
    ([*COLLECT[:-1], "/proc/x"], "--out"),
    ([*COLLECT[:-1], "/dev/null/x"], "--out"),
]


@pytest.mark.parametrize(("args", "store", "name"), FILE_CASES,
                         ids=[f"{' '.join(a[:2])} {a[a.index('FILE') - 1]} {n}" for a, _, n in FILE_CASES])
def test_every_file_option_refuses_a_hostile_file(args, store, name, tmp_path, request):
    path = tmp_path / name
    content = HOSTILE_FILES[name]
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    home = request.getfixturevalue("blocks_home") if store else tmp_path / "home"
    trial = next(iter(sorted((home / "datasets" / "trials").glob("*/*.mcap"))), None) if store else None
    args = [str(path) if a == "FILE" else str(trial) if a == "TRIAL" else a for a in args]
    _check([*args], name, home)


@pytest.mark.parametrize(("args", "needle"), PLACE_CASES, ids=[" ".join(a)[:50] for a, _ in PLACE_CASES])
def test_a_place_that_is_no_folder(args, needle, tmp_path):
    res = runner.invoke(app, args)
    assert res.exit_code == 2 and "Traceback" not in res.output and needle in res.output, res.output


# -- a stored trial's bytes, damaged (issue 32) ------------------------------------------------------

#: Where one byte of a short canonical trial log is flipped: 64 places spread over the whole file,
#: and every byte of its last 96 (footer, summary offsets, data-end record), where a flip was once
#: read past. Fractions of the file's size, so the cases do not depend on its exact length.
FLIP_CASES = [("spread", k / 63) for k in range(64)] + [("tail", -k) for k in range(1, 97)]
#: Where the same file is cut short (fractions of its size).
CUT_CASES = [k / 24 for k in range(24)]


@pytest.fixture(scope="module")
def canonical_log(tmp_path_factory) -> bytes:
    from tests.store.fixtures import sim_trial

    return sim_trial(tmp_path_factory.mktemp("flip") / "t.mcap", "cake", 0, time_limit=0.5).read_bytes()


def _refused(path: Path, home: Path) -> None:
    res = runner.invoke(app, ["--json", "--home", str(home), "ingest", str(path)])
    assert res.exit_code == 2 and "Traceback" not in res.output, f"{path.name}: {res.output[-400:]}"
    assert '"rejected"' in res.stdout and path.name in res.stdout, res.stdout[-400:]
    assert not list((home / "datasets" / "trials").glob("*/*.mcap"))  # nothing stored


@pytest.mark.parametrize(("where", "at"), FLIP_CASES, ids=[f"{w}{a:+.3f}" if w == "spread" else f"{w}{a}"
                                                            for w, a in FLIP_CASES])
def test_a_flipped_byte_anywhere_is_a_rejected_file(where, at, canonical_log, tmp_path):
    data = bytearray(canonical_log)
    pos = round(at * (len(data) - 1)) if where == "spread" else len(data) + at
    data[pos] ^= 0x20
    (tmp_path / "flipped.mcap").write_bytes(bytes(data))
    _refused(tmp_path / "flipped.mcap", tmp_path / "home")


@pytest.mark.parametrize("at", CUT_CASES, ids=[f"{a:.3f}" for a in CUT_CASES])
def test_a_file_cut_anywhere_is_a_rejected_file(at, canonical_log, tmp_path):
    (tmp_path / "cut.mcap").write_bytes(canonical_log[:round(at * len(canonical_log))])
    _refused(tmp_path / "cut.mcap", tmp_path / "home")


def _special(kind: str, folder: Path) -> Path:
    import os
    import socket

    path = folder / "x.mcap"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(path))
        sock.close()
    elif kind == "folder":
        path.mkdir()
    elif kind == "dangling-link":
        path.symlink_to(folder / "nothing.mcap")
    elif kind == "link-loop":
        path.symlink_to(folder / "y.mcap")
        (folder / "y.mcap").symlink_to(path)
    return path


#: Files that are not what their name claims, given as the path and met inside a searched folder.
SPECIAL_CASES = [(k, inside) for k in ("fifo", "socket", "folder", "dangling-link", "link-loop")
                 for inside in (False, True)]


@pytest.mark.parametrize(("kind", "inside"), SPECIAL_CASES,
                         ids=[f"{k}{'-in-folder' if i else ''}" for k, i in SPECIAL_CASES])
def test_a_file_that_is_not_what_it_claims_is_refused_at_once(kind, inside, tmp_path):
    import os

    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes here")
    folder = tmp_path / "in"
    folder.mkdir()
    path = _special(kind, folder)
    res = runner.invoke(app, ["--home", str(tmp_path / "home"), "ingest", str(folder if inside else path)])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output[-400:]
    assert "x.mcap" in res.output or str(folder) in res.output, res.output[-400:]


def test_the_matrix_is_large():
    """The note reports this count (issue 16: at least the cases it lists)."""
    n = (len(RIG_CASES) + 2 * len(RIG_CASES[::5]) + len(MPC_CASES) + len(RANGE_CASES) + len(OPTION_CASES)
         + len(TRAIN_CASES) + len(STORE_CASES) + len(FILE_CASES) + len(PLACE_CASES))
    assert n >= 250
    damaged = len(FLIP_CASES) + len(CUT_CASES) + len(SPECIAL_CASES)  # issue 32's families
    assert damaged >= 190 and n + damaged >= 440
