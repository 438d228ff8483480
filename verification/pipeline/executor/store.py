"""The results of finished jobs, one pickle per job (``OUT/.jobs/<hash>.pkl``)."""

from __future__ import annotations

import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

STORE_FORMAT = "jetcub-job/1"


class ResultStore:
    """The results of finished jobs, one pickle per job under ``root`` (``OUT/.jobs``)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    def path(self, h: str) -> Path:
        return self.root / f"{h}.pkl"

    def get(self, h: str) -> tuple[bool, Any]:
        """``(True, result)`` for a stored job, ``(False, None)`` otherwise (an unreadable file
        counts as absent: it is recomputed and overwritten)."""
        p = self.path(h)
        try:
            with open(p, "rb") as f:
                rec = pickle.load(f)
        except FileNotFoundError:
            return False, None
        except Exception as exc:  # noqa: BLE001 - a damaged entry is recomputed
            print(f"jetcub executor: ignoring the unreadable stored result {p} ({type(exc).__name__}: {exc})",
                  file=sys.stderr)
            return False, None
        if not isinstance(rec, dict) or rec.get("format") != STORE_FORMAT or rec.get("hash") != h:
            return False, None
        return True, rec["result"]

    def put(self, h: str, result: Any, **meta: Any) -> Path:
        from reports.atomic import atomic_write_bytes

        rec = {"format": STORE_FORMAT, "hash": h, **meta, "stored": time.time(), "result": result}
        return atomic_write_bytes(self.path(h), pickle.dumps(rec, protocol=pickle.HIGHEST_PROTOCOL))

    def hashes(self) -> set[str]:
        return {p.stem for p in self.root.glob("*.pkl")} if self.root.is_dir() else set()


def saved_files_exist(job: Any, result: Any) -> bool:
    """A ``reusable`` check for :func:`verification.pipeline.campaign.run_job` results: a stored result that
    names a trace file is reused only while that file exists."""
    return not (isinstance(result, dict) and result.get("trace")) or Path(result["trace"]).is_file()
