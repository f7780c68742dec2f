"""Names: a trailing newline is not a name, and a run name too long for its id is refused when the
run is created (issue 16, defects 8 and 9)."""

from __future__ import annotations

import pytest

from cutlab.errors import InputError
from cutlab.model.runs import new_run_dir
from cutlab.paths import Home, check_name, is_trial_id


@pytest.mark.parametrize("bad", ["nl\n", "a\n", "x\r\n", "ok\nmore", "", "Upper", "a/b", "..", "a" * 65])
def test_bad_names_are_refused(bad):
    with pytest.raises(InputError, match="lowercase"):
        check_name(bad)


def test_trial_ids_with_a_newline_are_not_ids():
    assert is_trial_id("0" * 64) and not is_trial_id("0" * 64 + "\n")


def test_a_run_name_too_long_for_its_id_is_refused_at_creation(tmp_path):
    home = Home(tmp_path)
    longest = "r" * 45
    run = new_run_dir(home, longest)
    assert check_name(run.name, "run id") == run.name  # an id every later command accepts
    with pytest.raises(InputError, match="at most 45 characters"):
        new_run_dir(home, "r" * 46)


def test_the_cli_refuses_a_dataset_name_with_a_newline(tmp_path):
    from typer.testing import CliRunner

    from cutlab.cli import app
    from cutlab.store.trials import TrialStore

    TrialStore(Home(tmp_path)).close()  # an (empty) store, so that the name is what is refused
    res = CliRunner().invoke(app, ["--home", str(tmp_path), "dataset", "create", "nl\n"])
    assert res.exit_code == 2 and "lowercase" in res.output
    assert not (tmp_path / "datasets" / "nl\n").exists()
