"""A tuning run's checkpoint: a ``fit.FitState`` as the bytes of one ``.npz`` file (the
arrays bit for bit, the counters and history as JSON inside it), and the fingerprint
of the run it belongs to, so that ``--resume`` continues only the run that wrote it.

The command line writes it atomically beside the output folder (``path_for``) after
each validation step, and removes it once the outputs are written.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile

import numpy as np

from jaxplace.base.errors import InputError
from jaxplace.evaluation.tune.fit import FitState, History

#: Format version of the file (a checkpoint of another version is refused).
VERSION = 1
#: Most bytes a checkpoint may unpack to (its zip directory's sizes, checked before
#: anything is unpacked): a run of 100,000 steps writes a few MB; more is no checkpoint
#: of ours (a zip bomb).
MAX_UNPACKED_BYTES = 256 * 1024 * 1024


def path_for(out) -> str:
    """Where the checkpoint of a run writing folder ``out`` lives."""
    return f"{str(out).rstrip('/')}.checkpoint.npz"


def fingerprint(config) -> str:
    """What a checkpoint must have been made with to be resumed: every setting of the
    run (``TuneConfig``) and the package's version."""
    from jaxplace import __version__

    return hashlib.sha256(f"{__version__} {config!r}".encode()).hexdigest()


def to_bytes(state: FitState, print_: str) -> bytes:
    arrays = {f"z/{k}": v for k, v in state.z.items()}
    arrays |= {f"best/{k}": v for k, v in state.best.items()}
    arrays |= {f"opt/{i}": np.asarray(x) for i, x in enumerate(state.opt)}
    meta = {
        "version": VERSION,
        "fingerprint": print_,
        "step": state.step,
        "best_step": state.best_step,
        "best_val": state.best_val,
        "bad": state.bad,
        "opt_leaves": len(state.opt),
        "history": state.history._asdict(),
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def from_bytes(data: bytes, print_: str, file: str) -> FitState:
    """The state in a checkpoint's bytes; ``InputError`` naming ``file`` if they are not
    a checkpoint of this run."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            unpacked = sum(i.file_size for i in z.infolist())
    except (OSError, ValueError, zipfile.BadZipFile):
        raise InputError("not a jaxplace tune checkpoint (delete it to start again)", file=file) from None
    if unpacked > MAX_UNPACKED_BYTES:
        raise InputError(
            f"not a jaxplace tune checkpoint: it unpacks to {unpacked:,} bytes, more than "
            f"{MAX_UNPACKED_BYTES:,} (delete it to start again)",
            file=file,
        )
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, UnicodeDecodeError):
        raise InputError("not a jaxplace tune checkpoint (delete it to start again)", file=file) from None
    if not isinstance(meta, dict) or meta.get("version") != VERSION:
        raise InputError("a checkpoint of another version of jaxplace (delete it to start again)", file=file)
    if meta.get("fingerprint") != print_:
        raise InputError(
            "a checkpoint of a run with other settings: resume with the same command, or delete it", file=file
        )
    part = lambda prefix: {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}  # noqa: E731
    opt = part("opt/")
    return FitState(
        step=int(meta["step"]),
        z=part("z/"),
        opt=[opt[str(i)] for i in range(int(meta["opt_leaves"]))],
        best=part("best/"),
        best_step=int(meta["best_step"]),
        best_val=float(meta["best_val"]),
        bad=int(meta["bad"]),
        history=History(**{k: list(v) for k, v in meta["history"].items()}),
    )


__all__ = ["MAX_UNPACKED_BYTES", "VERSION", "fingerprint", "from_bytes", "path_for", "to_bytes"]
