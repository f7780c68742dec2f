"""Reading real YuMi cutting runs (``rostopic echo -p`` CSV folders) into TrialLogs."""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zstandard

from cutlab.errors import InputError
from cutlab.ingest.rostopic_csv import (
    RunDescription,
    find_run_folders,
    is_run_folder,
    read_descriptions,
    read_run,
    source_sha256,
)
from cutlab.trial import TrialLog

REPO = Path(__file__).resolve().parents[2]
REAL = (REPO / ".." / "shared" / "real-cutting").resolve()
needs_real = pytest.mark.skipif(
    not (REAL / "descriptions.csv").is_file(),
    reason=f"real cutting runs not found at {REAL} (CI keeps ../shared beside the repo)",
)

FILES = ("f_ref.txt", "forces.txt", "positions.txt", "trajectory.txt", "velocities.txt")
ROLE_FILES = {"ee_pose": "positions.txt", "wrench": "forces.txt", "reference_force": "f_ref.txt"}


# ------------------------------------------------------------------------------------------ helpers


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header and data rows of a CSV file, read with the csv module (independent of the reader)."""
    with path.open(newline="") as f:
        rows = [r for r in csv.reader(f) if r]
    return rows[0], rows[1:]


def _stamps(path: Path) -> list[int]:
    header, rows = _rows(path)
    col = header.index("field.header.stamp") if "field.header.stamp" in header else 0
    return [int(r[col]) for r in rows]


def assert_logs_equal(a: TrialLog, b: TrialLog) -> None:
    for group in ("series", "sim", "aux"):
        ga, gb = getattr(a, group), getattr(b, group)
        assert ga.keys() == gb.keys(), group
        for k in ga:
            assert ga[k].t_ns.dtype == gb[k].t_ns.dtype == np.int64
            assert np.array_equal(ga[k].t_ns, gb[k].t_ns), (group, k)
            assert ga[k].values.tobytes() == gb[k].values.tobytes(), (group, k)
    assert a.metadata == b.metadata
    assert json.dumps(a.metadata, sort_keys=True) == json.dumps(b.metadata, sort_keys=True)
    assert a.attachments == b.attachments


_HDR_V3 = (
    "%time,field.header.seq,field.header.stamp,field.header.frame_id,"
    "field.vector.x,field.vector.y,field.vector.z"
)
_HDR_WRENCH = (
    "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.wrench.force.x,"
    "field.wrench.force.y,field.wrench.force.z,field.wrench.torque.x,field.wrench.torque.y,field.wrench.torque.z"
)


def _write_run(folder: Path, n: int = 5, optional: bool = True, stamps: bool = True) -> Path:
    """A small synthetic run folder in the rostopic echo -p layout."""
    folder.mkdir(parents=True, exist_ok=True)
    t0 = 1_588_857_079_993_000_000

    def stamped(i: int) -> str:
        t = t0 + i * 5_000_000
        return f"{t + 100_000},{4400 + i},{t if stamps else 0},,"

    (folder / "positions.txt").write_text(
        _HDR_V3 + "\n" + "".join(f"{stamped(i)}0.5,{-0.2 + 1e-4 * i!r},0.21\n" for i in range(n))
    )
    (folder / "forces.txt").write_text(
        _HDR_WRENCH + "\n" + "".join(f"{stamped(i)}0.1,-0.2,{0.3 * i!r},0.0,0.0,0.0\n" for i in range(n))
    )
    if optional:
        (folder / "f_ref.txt").write_text(
            _HDR_V3 + "\n" + "".join(f"{stamped(i)}0.0,1.5,6.0\n" for i in range(n))
        )
        (folder / "trajectory.txt").write_text(
            "%time,field.data\n" + "".join(f"{t0 + i * 6_666_666},-0.2\n" for i in range(n))
        )
        (folder / "velocities.txt").write_text(
            "%time,field.header.seq,field.header.stamp,field.header.frame_id,field.array.layout.data_offset,"
            + ",".join(f"field.array.data{j}" for j in range(7))
            + "\n"
            + "".join(f"{stamped(i)}0," + ",".join(["0.01"] * 7) + "\n" for i in range(n))
        )
    return folder


def _error(fn, *args, **kwargs) -> str:
    with pytest.raises(InputError) as info:
        fn(*args, **kwargs)
    assert info.value.exit_code == 2
    return str(info.value)


# ------------------------------------------------------------------------------------- descriptions


@needs_real
def test_descriptions_parse_the_published_table() -> None:
    d = read_descriptions(REAL / "descriptions.csv")
    assert len(d) == 34
    assert list(d) == sorted(d)
    assert all(isinstance(v, RunDescription) and v.run == k for k, v in d.items())
    assert d["06_05/06"] == RunDescription("06_05/06", "carrot", 0.001, 2.0, 0.03, 1, 0.02)
    assert d["12_05/17"] == RunDescription("12_05/17", "potato", 0.008, 4.0, 0.05, 3, 0.01)
    assert isinstance(d["06_05/06"].repetitions, int)
    unknown = d["12_05/25"]
    assert unknown.object == "unknown"
    assert (
        unknown.k_a,
        unknown.stroke_duration,
        unknown.sawing_range,
        unknown.repetitions,
        unknown.z_decrement,
    ) == (None,) * 5
    objects = [v.object for v in d.values()]
    assert (objects.count("carrot"), objects.count("potato"), objects.count("unknown")) == (14, 19, 1)
    known = [v for v in d.values() if v.k_a is not None]
    assert all(1e-3 <= v.k_a <= 1e-2 and 0.03 <= v.sawing_range <= 0.05 for v in known)


_DESC_HEADER = "Folder name;Ka;Duration (s);Sawing range (m);Repetitions;Z decrements (m);Object\n"


@pytest.mark.parametrize(
    ("body", "problem"),
    [
        ("", "empty file"),
        ("Folder;Ka\n06_05/06;0,001\n", "line 1: header"),
        (_DESC_HEADER, "no runs"),
        (_DESC_HEADER + "06_05/06;0,001;2;0,03;1;carrot\n", "line 2: expected 7 fields, found 6"),
        (
            _DESC_HEADER + "06_05/06;0,001;2;0,03;1;0,02;carrot\n06_05/07;0,0x1;2;0,03;1;0,02;carrot\n",
            "line 3: Ka '0,0x1' is not a number",
        ),
        (_DESC_HEADER + "06_05/06;0,001;;0,03;1;0,02;carrot\n", "line 2: run 06_05/06 lacks Duration (s)"),
        (_DESC_HEADER + "06_05/06;0,001;2;0,03;1,5;0,02;carrot\n", "line 2: Repetitions '1,5'"),
        (_DESC_HEADER + "06_05/06;-0,001;2;0,03;1;0,02;carrot\n", "line 2: Ka '-0,001' must be > 0"),
        (
            _DESC_HEADER + "06_05/06;0,001;2;0,03;1;0,02;carrot\n06_05/06;0,001;2;0,03;1;0,02;carrot\n",
            "line 3: run 06_05/06 is described twice",
        ),
        (_DESC_HEADER + "06_05/06;0,001;2;0,03;1;0,02;\n", "line 2: empty object"),
    ],
)
def test_descriptions_errors_name_file_and_line(tmp_path: Path, body: str, problem: str) -> None:
    path = tmp_path / "descriptions.csv"
    path.write_text(body)
    msg = _error(read_descriptions, path)
    assert str(path) in msg
    assert problem in msg


def test_descriptions_missing_file(tmp_path: Path) -> None:
    msg = _error(read_descriptions, tmp_path / "nope.csv")
    assert "nope.csv" in msg


def test_descriptions_accept_blank_lines_bom_and_crlf(tmp_path: Path) -> None:
    path = tmp_path / "descriptions.csv"
    path.write_bytes(
        ("\ufeff" + _DESC_HEADER + "06_05/06;0,001;2;0,03;1;0,02;carrot\n\n12_05/25;;;;;;unknown\n")
        .replace("\n", "\r\n")
        .encode()
    )
    d = read_descriptions(path)
    assert d["06_05/06"].k_a == 0.001 and d["12_05/25"].k_a is None


# ------------------------------------------------------------------------------------------ folders


@needs_real
def test_find_run_folders() -> None:
    runs = find_run_folders(REAL)
    assert len(runs) == 34
    assert runs == sorted(runs)
    assert runs[0].parts[-2:] == ("06_05", "06") and runs[-1].parts[-2:] == ("12_05", "25")
    assert set("/".join(r.parts[-2:]) for r in runs) == set(read_descriptions(REAL / "descriptions.csv"))
    assert find_run_folders(REAL / "06_05" / "12") == [REAL / "06_05" / "12"]
    assert is_run_folder(REAL / "06_05" / "12")
    assert not is_run_folder(REAL / "06_05") and not is_run_folder(REAL / "descriptions.csv")


def test_find_run_folders_synthetic(tmp_path: Path) -> None:
    _write_run(tmp_path / "b" / "02")
    _write_run(tmp_path / "a" / "01", optional=False)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "forces.txt").write_text("")  # no positions.txt: not a run
    assert find_run_folders(tmp_path) == [tmp_path / "a" / "01", tmp_path / "b" / "02"]
    assert "not a folder" in _error(find_run_folders, tmp_path / "missing")


# ---------------------------------------------------------------------------------------- real runs

# run: (object, k_a, rows of positions/forces/f_ref, rows of trajectory, wrench span in s)
REAL_RUNS = {
    "06_05/06": ("carrot", 0.001, 838, 602, 3.249),
    "12_05/03": ("potato", 0.005, 3052, 2400, 13.829),  # forces/positions end with a blank line
    "12_05/25": ("unknown", None, 3706, 2700, 15.904),  # published without a description
}


@pytest.fixture(scope="module")
def descriptions() -> dict[str, RunDescription]:
    if not (REAL / "descriptions.csv").is_file():
        pytest.skip(f"real cutting runs not found at {REAL}")
    return read_descriptions(REAL / "descriptions.csv")


@needs_real
@pytest.mark.parametrize("run", sorted(REAL_RUNS))
def test_read_real_run(run: str, descriptions: dict[str, RunDescription]) -> None:
    obj, k_a, rows, traj_rows, span = REAL_RUNS[run]
    folder = REAL / run
    log = read_run(folder, descriptions[run])

    assert set(log.series) == {"ee_pose", "wrench", "reference_force"}
    assert set(log.aux) == {"desired_y"}
    for role, name in ROLE_FILES.items():
        s = log.series[role]
        stamps = _stamps(folder / name)
        assert len(s) == len(stamps) == rows
        assert s.t_ns.tolist() == stamps  # header stamps, kept in file order
        assert s.values.dtype == np.float64 and s.values.flags.c_contiguous
    assert log.series["ee_pose"].values.shape == (rows, 7)
    assert log.series["wrench"].values.shape == (rows, 6)
    assert log.series["reference_force"].values.shape == (rows, 3)
    assert np.array_equal(log.series["ee_pose"].values[:, 3:], np.tile([0.0, 0.0, 0.0, 1.0], (rows, 1)))
    traj = log.aux["desired_y"]
    assert traj.values.shape == (traj_rows, 1)
    assert traj.t_ns.tolist() == _stamps(folder / "trajectory.txt")  # %time: Float64 has no header
    assert log.series["wrench"].duration_s == pytest.approx(span, abs=1e-3)
    assert log.samples == rows

    md = log.metadata
    assert md["source"] == "real" and md["run"] == run and md["object"] == obj
    assert md["pose_orientation"] == "not recorded"
    assert md["robot"] == "ABB YuMi IRB 14000, OptoForce 6-axis F/T sensor"
    if k_a is None:
        assert md["controller"] == {"name": "unknown", "params": {}}
    else:
        d = descriptions[run]
        assert md["controller"] == {
            "name": "fixed",
            "params": {
                "k_a": k_a,
                "stroke_duration": d.stroke_duration,
                "sawing_range": d.sawing_range,
                "repetitions": d.repetitions,
                "z_decrement": d.z_decrement,
            },
        }
    assert set(md["rates"]) == set(log.series)
    assert all(150 < r < 300 for r in md["rates"].values())
    assert md["rates"]["wrench"] == pytest.approx((rows - 1) / span, rel=1e-3)
    json.dumps(md)  # JSON-serialisable


@needs_real
def test_real_values_are_the_exact_float64_of_the_text(descriptions: dict[str, RunDescription]) -> None:
    folder = REAL / "06_05" / "12"
    log = read_run(folder, descriptions["06_05/12"])
    header, rows = _rows(folder / "forces.txt")
    cols = [header.index(f"field.wrench.{k}.{a}") for k in ("force", "torque") for a in "xyz"]
    expected = np.array([[float(r[c]) for c in cols] for r in rows])
    assert log.series["wrench"].values.tobytes() == expected.tobytes()
    header, rows = _rows(folder / "trajectory.txt")
    assert log.aux["desired_y"].values[:, 0].tolist() == [float(r[1]) for r in rows]


@needs_real
def test_real_run_deterministic_and_location_independent(
    tmp_path: Path, descriptions: dict[str, RunDescription]
) -> None:
    first = read_run(REAL / "06_05" / "06", descriptions["06_05/06"])
    second = read_run(REAL / "06_05" / "06", descriptions["06_05/06"])
    assert_logs_equal(first, second)
    # The same files elsewhere give the same log: nothing about the location is recorded.
    copy = tmp_path / "elsewhere" / "06_05" / "06"
    shutil.copytree(REAL / "06_05" / "06", copy)
    assert_logs_equal(first, read_run(copy, descriptions["06_05/06"]))
    text = json.dumps(first.metadata)
    assert str(REAL) not in text and str(tmp_path) not in text


@needs_real
def test_real_attachments_hold_the_original_bytes(descriptions: dict[str, RunDescription]) -> None:
    folder = REAL / "12_05" / "25"
    log = read_run(folder, descriptions["12_05/25"])
    assert sorted(log.attachments) == [f"source/{n}.zst" for n in FILES]
    shas = {}
    for name in FILES:
        media_type, blob = log.attachments[f"source/{name}.zst"]
        assert media_type == "application/zstd"
        original = (folder / name).read_bytes()
        assert zstandard.ZstdDecompressor().decompress(blob) == original
        assert len(blob) < len(original)
        shas[name] = hashlib.sha256(original).hexdigest()
    prov = log.metadata["provenance"]
    assert prov["format"] == "rostopic-csv"
    assert prov["source_files"] == shas
    assert prov["source_sha256"] == source_sha256(shas)
    assert prov["time_source"]["forces.txt"] == "field.header.stamp"
    assert prov["time_source"]["trajectory.txt"] == "%time"


@needs_real
def test_real_truncated_copy_is_rejected(tmp_path: Path) -> None:
    copy = tmp_path / "06_05" / "06"
    shutil.copytree(REAL / "06_05" / "06", copy)
    data = (copy / "forces.txt").read_bytes()
    (copy / "forces.txt").write_bytes(data[: len(data) - 40])  # cut mid-line, in the last sample
    msg = _error(read_run, copy)
    assert str(copy / "forces.txt") in msg and "truncated" in msg
    # The same cut followed by a newline: a ragged line, caught by its field count.
    (copy / "forces.txt").write_bytes(data[: data.rindex(b",", 0, len(data) - 40)] + b"\n")
    msg = _error(read_run, copy)
    assert str(copy / "forces.txt") in msg and "line 839 has 7 fields, the header has 10" in msg


# --------------------------------------------------------------------------------- synthetic folders


def test_synthetic_run_reads(tmp_path: Path) -> None:
    folder = _write_run(tmp_path / "d" / "07")
    log = read_run(folder, object_name="cucumber")
    assert log.metadata["run"] == "d/07" and log.metadata["object"] == "cucumber"
    assert log.metadata["controller"] == {"name": "unknown", "params": {}}
    assert len(log.series["wrench"]) == 5 and log.series["wrench"].values[:, 2].tolist()[1] == 0.3
    assert log.series["ee_pose"].t_ns.tolist() == [
        1_588_857_079_993_000_000 + i * 5_000_000 for i in range(5)
    ]
    log2 = read_run(folder, RunDescription("x/1", "leek", 0.005, 3.0, 0.04, 2, 0.01), "ignored", run_id="x/1")
    assert log2.metadata["object"] == "leek" and log2.metadata["run"] == "x/1"
    assert log2.metadata["controller"]["name"] == "fixed"
    assert log2.metadata["controller"]["params"]["repetitions"] == 2


def test_optional_files_may_be_absent(tmp_path: Path) -> None:
    log = read_run(_write_run(tmp_path / "r", optional=False))
    assert set(log.series) == {"ee_pose", "wrench"} and log.aux == {}
    assert sorted(log.attachments) == ["source/forces.txt.zst", "source/positions.txt.zst"]
    assert log.metadata["object"] == "unknown"


def test_zero_header_stamps_fall_back_to_receive_time(tmp_path: Path) -> None:
    log = read_run(_write_run(tmp_path / "r", stamps=False))
    t0 = 1_588_857_079_993_000_000
    assert log.series["wrench"].t_ns.tolist() == [t0 + i * 5_000_000 + 100_000 for i in range(5)]
    assert log.metadata["provenance"]["time_source"]["forces.txt"] == "%time"


def test_trailing_blank_lines_are_not_samples(tmp_path: Path) -> None:
    folder = _write_run(tmp_path / "r")
    with (folder / "forces.txt").open("a") as f:
        f.write("\n\n")
    assert len(read_run(folder).series["wrench"]) == 5


def test_missing_required_file(tmp_path: Path) -> None:
    folder = _write_run(tmp_path / "r")
    (folder / "forces.txt").unlink()
    msg = _error(read_run, folder)
    assert str(folder / "forces.txt") in msg and "missing" in msg
    assert "not a folder" in _error(read_run, tmp_path / "nothing")


@pytest.mark.parametrize(
    ("name", "edit", "problem"),
    [
        (
            "forces.txt",
            lambda t: t.replace(",field.wrench.torque.y", ",field.wrench.torque_y"),
            "missing column(s) field.wrench.torque.y",
        ),
        (
            "f_ref.txt",
            lambda t: t.replace("field.vector.z", "field.vector.w"),
            "missing column(s) field.vector.z",
        ),
        ("trajectory.txt", lambda t: t.replace("field.data", "data"), "missing column(s) field.data"),
        ("positions.txt", lambda t: "", "empty file"),
        ("positions.txt", lambda t: "\n\n", "empty file"),
        ("positions.txt", lambda t: t.split("\n")[0] + "\n", "no samples"),
        ("positions.txt", lambda t: t[:-1] + "0", "truncated"),
        (
            "positions.txt",
            lambda t: t.replace(",0.21\n", ",0.21,9\n", 1),
            "line 2 has 8 fields, the header has 7",
        ),
        ("positions.txt", lambda t: t.replace(",0.21\n", "\n", 2), "line 2 has 6 fields"),
        ("positions.txt", lambda t: t.replace("\n", "\n\n", 2), "line 2 is empty"),
        (
            "positions.txt",
            lambda t: t.replace("0.5,", "0.5x,", 1),
            "line 2, column field.vector.x: '0.5x' is not a number",
        ),
        (
            "positions.txt",
            lambda t: t.replace(",0.5,", ",,", 1),
            "line 2, column field.vector.x: '' is not a number",
        ),
        (
            "forces.txt",
            lambda t: t.replace(",4401,1588", ",4401,x1588", 1),
            "line 3, column field.header.stamp: 'x1588",
        ),
        ("forces.txt", lambda t: t.replace("1588857079993100000,", "1.5e18,", 1), "column %time: '1.5e18'"),
        (
            "forces.txt",
            lambda t: t.replace("1588857079993100000,", "99999999999999999999,", 1),
            "does not fit in int64",
        ),
        ("forces.txt", lambda t: t.replace("%time,", "time,", 1), "line 1: not a rostopic echo -p header"),
        ("trajectory.txt", lambda t: t.replace("-0.2\n", "-0.2,1\n", 1), "line 2 has 3 fields"),
    ],
)
def test_bad_files_raise_input_error_naming_them(tmp_path: Path, name: str, edit, problem: str) -> None:
    folder = _write_run(tmp_path / "r")
    path = folder / name
    path.write_text(edit(path.read_text()))
    msg = _error(read_run, folder)
    assert str(path) in msg
    assert problem in msg


def test_nan_values_are_kept(tmp_path: Path) -> None:
    """A literal ``nan`` is a recorded value, not a parse error: the validator judges it."""
    folder = _write_run(tmp_path / "r")
    path = folder / "forces.txt"
    path.write_text(path.read_text().replace("0.1,-0.2,0.0,", "nan,-0.2,0.0,", 1))
    assert np.isnan(read_run(folder).series["wrench"].values[0, 0])


def test_a_folder_in_place_of_forces_txt_is_a_refused_run_not_a_silent_skip(tmp_path: Path) -> None:
    """(issue 16, defect 14) The run is found (by its file names) and refused, naming the folder."""
    from cutlab.ingest.run import KIND_CSV, discover

    run = _write_run(tmp_path / "06_05" / "07")
    (run / "forces.txt").unlink()
    (run / "forces.txt").mkdir()
    assert is_run_folder(run) and discover([tmp_path]) == [(run, KIND_CSV)]
    assert "forces.txt: is a folder" in _error(read_run, run, None, object_name="carrot")


def test_an_unknown_role_in_a_topic_map_names_the_file(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cutlab.cli import app

    tmap = tmp_path / "topics.toml"
    tmap.write_text('wrench = "/w"\nforce = "/f"\n')
    res = CliRunner().invoke(app, ["--home", str(tmp_path / "h"), "ingest", str(tmp_path), "--topic-map",
                                   str(tmap)])
    assert res.exit_code == 2 and f"{tmap}: unknown role 'force'" in res.output
