"""The node's ``survey_log`` parameter: each final result appended as a run of a survey folder, the same
record and tables as ``dov-align survey`` writes (:mod:`dov_align_ros.core.survey_record`,
:mod:`dov_align_ros.core.survey_table`), so a campaign of live nodes gives the table of replaying its bags.
"""

from __future__ import annotations

from ..core.config import AlignmentConfig
from ..core.provenance import params_hash, software_commit
from ..core.result import AlignmentResult
from ..core.survey_record import record_from_result, record_key
from ..core.survey_table import append_run

__all__ = ["log_final_result"]


def log_final_result(directory: str, res: AlignmentResult, source: str, site, site_source: str,
                     cfg: AlignmentConfig, turntable_joint: str, logger) -> dict | None:
    """Append ``res`` (run id from the node's name and the final stamp) and rebuild the tables; the
    record, or None when writing failed (logged: a full disk must not stop the node). ``site_source`` as
    ``dov-align replay`` names it (``parameters``, ``fix (/fix)``)."""
    try:
        rec = record_from_result(res, kind="node", source=source, site=site, site_source=site_source,
                                 run_id=record_key("node", source, res.stamp_ns),
                                 params_hash=params_hash(cfg, turntable_joint), commit=software_commit())
        tables = append_run(directory, rec)
    except Exception as exc:  # noqa: BLE001
        logger.error(f"survey_log {directory}: cannot append the result: {exc}")
        return None
    logger.info(f"survey_log: run {rec['run_id']} appended to {directory} ({len(tables.runs)} runs, "
                f"{len(tables.results)} stations)")
    return rec
