"""The campaign report: cutting rates, paired comparisons, seen/unseen classes, force-critical points.

:func:`write_report` writes ``report.md``, a self-contained ``report.html`` (figures inlined as
base64 PNG) and ``figures/*.png`` into a campaign folder. Both documents are rendered from one list
of blocks, so they always say the same thing. Trial logs that are missing or unreadable are named
in the report instead of failing it: a campaign whose MCAPs were pruned still gets its tables.

Modules: ``document`` (blocks, Markdown and HTML), ``trials`` (trial logs, stall onset),
``figures`` (matplotlib), ``sections``, ``model_section`` and ``trial_sections`` (the report's parts),
``write``.
"""

from cutlab.eval.report.context import ReportCampaign
from cutlab.eval.report.trial_sections import FORCE_CRITICAL_CLASS, POTATO_CLASS
from cutlab.eval.report.trials import STALL_ADVANCE_M, STALL_WINDOW_S, stall_onset
from cutlab.eval.report.write import Report, write_report

__all__ = ["FORCE_CRITICAL_CLASS", "POTATO_CLASS", "STALL_ADVANCE_M", "STALL_WINDOW_S", "Report",
           "ReportCampaign", "stall_onset", "write_report"]
