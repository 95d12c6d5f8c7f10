"""A campaign's folder: its files written atomically and tied together by a manifest written last."""

from __future__ import annotations

import hashlib
import json
import uuid
from pathlib import Path

from ..files import atomic_write, check_writable_folder, deferred_interrupt

__all__ = ["MANIFEST", "RUN_FILES", "prepare_out", "write_run", "read_run", "CampaignFolderError"]

#: The manifest: the run's parameters, its id and the digest of each of its files.
MANIFEST = "campaign.json"
#: Files of a run besides the manifest.
RUN_FILES = ("results.csv", "summary.json", "campaign.html", "settling_histogram.png",
             "rate_vs_level.png", "deflection_vs_mismatch.png")


class CampaignFolderError(ValueError):
    """A campaign folder that holds another run, or whose files do not belong together."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def prepare_out(out: str | Path, *, force: bool = False) -> Path:
    """Check ``--out`` before any computation: a writable folder that holds no other run
    (``force`` allows replacing one).

    Raises
    ------
    ValueError
        It is a file, cannot be created or written, or holds a run and ``force`` is false.
    """
    out = check_writable_folder(out, "--out")
    present = [n for n in (MANIFEST,) + RUN_FILES if (out / n).exists()]
    if present and not force:
        raise CampaignFolderError(
            f"--out = {str(out)!r}: holds another campaign run ({', '.join(present)}); "
            "choose another folder or pass --force to replace it")
    return out


def write_run(out: Path, manifest: dict, write_files) -> dict:
    """Write one run into ``out``: remove the old manifest first (so that an interruption
    never leaves a manifest beside files of another run), let ``write_files(out)`` write the
    run's files (each atomically), then write the manifest last, with a fresh run id and the
    SHA-256 of every file written. Ctrl-C is held until the manifest is written.
    Returns the manifest."""
    out = Path(out)
    with deferred_interrupt():
        (out / MANIFEST).unlink(missing_ok=True)
        for name in RUN_FILES:                     # stale files of a replaced run
            (out / name).unlink(missing_ok=True)
        write_files(out)
        files = {n: _sha256(out / n) for n in RUN_FILES if (out / n).exists()}
        manifest = dict(manifest, run_id=uuid.uuid4().hex, files=files)
        with atomic_write(out / MANIFEST) as fh:
            fh.write(json.dumps(manifest, indent=1, allow_nan=False))
    return manifest


def read_run(folder: str | Path, *, verify: bool = True) -> dict:
    """The manifest of the run in ``folder``, checked: readable JSON with the keys a replay
    needs, and (``verify``) every file it lists present with the recorded digest.

    Raises
    ------
    CampaignFolderError
        No manifest, a corrupt one, or files of different runs.
    """
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise CampaignFolderError(f"{folder}: no {MANIFEST} there (run flexbeam campaign "
                                  f"--out {folder} first)")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CampaignFolderError(f"{path}: not a readable campaign manifest ({exc})") from None
    need = {"cases": int, "seed": int, "spec": dict, "config_text": str, "files": dict,
            "run_id": str}
    if not isinstance(meta, dict):
        raise CampaignFolderError(f"{path}: not a JSON object")
    for k, t in need.items():
        if not isinstance(meta.get(k), t) or isinstance(meta.get(k), bool):
            raise CampaignFolderError(f"{path}: {k} = {meta.get(k)!r}: must be a "
                                      f"{t.__name__}")
    if meta["cases"] < 1 or meta["seed"] < 0:
        raise CampaignFolderError(f"{path}: cases = {meta['cases']}, seed = {meta['seed']}: "
                                  "must be >= 1 and >= 0")
    if verify:
        for name, digest in meta["files"].items():
            f = folder / name
            if name not in RUN_FILES:
                raise CampaignFolderError(f"{path}: lists an unknown file {name!r}")
            if not f.is_file() or _sha256(f) != digest:
                raise CampaignFolderError(
                    f"{folder}: {name} is not the file of run {meta['run_id']} (missing, "
                    "modified, or from another run)")
    return meta
