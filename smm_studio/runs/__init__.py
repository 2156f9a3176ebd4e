"""The run store: the only meeting point of trainer and studio."""

from smm_studio.runs.store import Run, RunStore, RunSummary, safe_name

__all__ = ["Run", "RunStore", "RunSummary", "safe_name"]
