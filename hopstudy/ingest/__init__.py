"""Ingest: one pure reader per raw format, kind detection, and the stage that stores them."""

from hopstudy.ingest.stage import FileResult, IngestReport, ingest_paths, plan_vs_actual

__all__ = ["FileResult", "IngestReport", "ingest_paths", "plan_vs_actual"]
