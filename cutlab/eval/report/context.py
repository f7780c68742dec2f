"""What the report's sections share: the campaign as the report sees it (:class:`ReportCampaign`)
and the tables and settings every section draws from (:class:`Context`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd

from cutlab.errors import InputError
from cutlab.rig.config import RigConfig

if TYPE_CHECKING:
    from cutlab.eval.protocol import CampaignDoc


@dataclass(frozen=True)
class Context:
    """What every section needs."""

    campaign_dir: Path
    results: pd.DataFrame
    summary: pd.DataFrame
    objects: list[str]
    controllers: list[str]
    colors: dict[str, str]
    seen: dict[str, bool] | None
    primary: str
    baseline: str
    critical_force: float
    stop_force: float
    table_height: float
    control_rate: float


#: Where ``campaign["rig"]`` does not give a threshold, the rig's own default holds.
_RIG_DEFAULTS = RigConfig()


def _names(value: Any) -> tuple[str, ...]:
    """Names from a campaign list whose items are str or dicts with a ``name``."""
    if not isinstance(value, list | tuple):
        return ()
    out: list[str] = []
    for item in value:
        name = item.get("name") if isinstance(item, dict) else item
        if isinstance(name, str | int) and str(name) not in out:
            out.append(str(name))
    return tuple(out)


@dataclass(frozen=True)
class ReportCampaign:
    """What the report says of its campaign: the header, the order of classes and controllers, the
    rig's force thresholds (N), table height (m) and control rate (Hz) it draws and counts with.

    ``protocol`` and ``tuning`` are rendered as tables whatever their shape (campaign.json's
    ``protocol`` and ``tuning``, JSON data); every other field is typed.
    """

    id: str | None = None
    name: str | None = None
    runs: tuple[str, ...] = ()
    objects: tuple[str, ...] = ()
    seeds: tuple[int, ...] | None = None
    controllers: tuple[str, ...] = ()
    protocol: Mapping[str, object] = field(default_factory=dict)
    tuning: object = None
    versions: Mapping[str, str] = field(default_factory=dict)
    critical_force: float = _RIG_DEFAULTS.critical_force
    stop_force: float = _RIG_DEFAULTS.stop_force
    table_height: float = _RIG_DEFAULTS.table_height
    control_rate: float = _RIG_DEFAULTS.control_rate

    @classmethod
    def of(cls, doc: CampaignDoc) -> ReportCampaign:
        """The report's view of a campaign document."""
        table = doc.to_dict()
        rig = doc.rig
        return cls(id=doc.id, name=doc.name, runs=doc.runs, objects=doc.objects, seeds=doc.seeds,
                   controllers=doc.controllers, protocol=table["protocol"], tuning=table["tuning"],
                   versions=dict(doc.versions), critical_force=rig.critical_force, stop_force=rig.stop_force,
                   table_height=rig.table_height, control_rate=rig.control_rate)

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> ReportCampaign:
        """From a campaign.json's content of any format (format 2 named one ``run``), or a partial
        one: what is absent is left out of the report, a rig threshold absent is the rig's default.

        Raises:
            InputError: a rig threshold that is not a number.
        """
        runs = doc.get("runs")
        if runs is None and doc.get("run") is not None:  # a campaign.json of format 2
            runs = [doc["run"]]
        seeds = doc.get("seeds")
        versions = doc.get("versions")
        protocol = doc.get("protocol")
        return cls(id=doc.get("id") or doc.get("campaign_id"), name=doc.get("name") or None,
                   runs=tuple(str(r) for r in runs or ()), objects=_names(doc.get("objects")),
                   seeds=tuple(int(x) for x in seeds) if isinstance(seeds, list | tuple) else None,
                   controllers=_names(doc.get("controllers")),
                   protocol=protocol if isinstance(protocol, dict) else {}, tuning=doc.get("tuning"),
                   versions=({str(k): str(v) for k, v in versions.items()}
                             if isinstance(versions, dict) else {}),
                   **{key: _rig_value(doc, key) for key in ("critical_force", "stop_force", "table_height",
                                                           "control_rate")})


def _rig_value(campaign: Mapping[str, Any], key: str) -> float:
    """``campaign["rig"][key]`` as a number; the :class:`RigConfig` default where it is absent."""
    default = getattr(_RIG_DEFAULTS, key)
    rig = campaign.get("rig") or {}
    value = rig.get(key, default) if isinstance(rig, dict) else default
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"campaign: rig.{key} must be a number, got {value!r}") from None
