"""``cutlab demo``: the main job end to end on a small default."""

from __future__ import annotations

from typing import Annotated

import typer

from cutlab.cli._backend import AddressOption, BackendOption, WorkersOption, backend_of
from cutlab.cli._progress import progress_bars
from cutlab.cli._state import compile_notice, emit, fail, state
from cutlab.cli.evaluate import result_lines
from cutlab.errors import CutlabError
from cutlab.paths import Home


def demo_command(
    ctx: typer.Context,
    quick: Annotated[bool, typer.Option("--quick", help="A first look in under 3 minutes.")] = False,
    workers: WorkersOption = 0,
    backend: BackendOption = "process",
    address: AddressOption = None,
) -> None:
    """Collect, ingest, preprocess, train, tune and evaluate on the rig (reuses what is there)."""
    import dataclasses

    from cutlab.workflows.demo import DemoConfig, run_demo

    cfg = DemoConfig.quick() if quick else DemoConfig.full()
    home = Home(state(ctx).home)
    try:
        cfg = dataclasses.replace(cfg, backend=backend_of(backend, workers, address))
        compile_notice()
        with progress_bars(ctx) as tick:
            out = run_demo(cfg, home, tick)
    except CutlabError as exc:
        fail(ctx, exc)
    st = out.steps
    done = (f"collected {st.collected} trials ({st.collect_skipped} already there), "
            f"ingested {st.ingested} ({st.ingest_duplicates} already stored), "
            f"dataset {st.dataset}, blocks {st.preprocess}, "
            f"run {'reused' if st.run_reused else 'trained'}, "
            f"{out.campaign.ran} evaluation trials run ({out.campaign.skipped} already there)")
    emit(ctx, out, "\n".join([done, f"run:    {out.run}", *result_lines(out.campaign)]))
