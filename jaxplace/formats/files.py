"""Reading input files and writing outputs so that nothing is clobbered, mixed or
left half written.

Inputs are read only from regular files (a FIFO would block, a device file may never
end), at most ``max_bytes`` of them.

Outputs:

* ``check_output_file`` / ``check_output_dir``: before any work starts, refuse an
  ``--out`` that is not a regular file or folder (a symlink, a device, a FIFO) or
  whose folder cannot be written, so a long run never fails at its very end.
* ``write_file``: one file through a temporary file in the same folder and
  ``os.replace``: the old file or the new one, never a part.
* ``append_file``: a record added to the end of a file whole or not at all: a
  failed write (a full disk) is cut off again, so no torn record is left.
* ``write_folder``: a set of files committed as one: written into a fresh temporary
  folder beside the target, which is then swapped with the target in one atomic
  ``renameat2(RENAME_EXCHANGE)`` (Linux); the old set is then deleted. A kill at any
  instant leaves the old set or the new one under the target's name. Where the
  exchange is not available, the old folder is first renamed aside and renamed back
  by the next run if it was killed in between. Temporaries left by a killed run are
  removed by the next run into the same target.
* ``output_lock``: while a run writes a target, it holds ``TARGET.lock``; a second run
  into the same target is refused in one line, and a lock left by a run that was
  killed (its process gone, on this host) is taken over.

Every failure raises ``InputError`` naming the path and ``--out``.

**Test-only hook.** ``JAXPLACE_TEST_KILL_AT=<point>`` in the environment makes
``write_folder`` kill its own process (``SIGKILL``, as a power cut or an OOM kill
would) at that point of the commit: ``written`` (the new set complete in its
temporary folder, nothing committed), ``committed`` (the new set in place, the old
set not yet deleted) or ``aside`` (the fallback without an atomic exchange: the old
set renamed aside, the new one not yet in place). ``JAXPLACE_TEST_NO_EXCHANGE=1``
forces that fallback. ``tests/evaluation/test_outputs.py`` kills ``jaxplace evaluate`` this way
and checks that the folder holds the old set or the new one, never a mix. Nothing
else reads these variables.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import secrets
import shutil
import signal
import socket
import stat
import time
from pathlib import Path

from jaxplace.base.errors import InputError

#: Largest input file read by default (bytes).
DEFAULT_MAX_BYTES = 256 * 1024 * 1024


def read_bytes(path, *, max_bytes: int = DEFAULT_MAX_BYTES, field: str | None = None) -> bytes:
    """The bytes of a regular file (not a FIFO, device or folder), at most ``max_bytes``."""
    name = str(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", file=name, field=field) from None
    except ValueError:  # an embedded NUL byte
        raise InputError(
            "cannot read: the path holds a NUL byte", file=name.replace("\0", "\\0"), field=field
        ) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError("cannot read: it is a folder, not a file", file=name, field=field)
    if not stat.S_ISREG(st.st_mode):
        raise InputError("cannot read: not a regular file", file=name, field=field)
    if st.st_size > max_bytes:
        raise InputError(f"cannot read: larger than {max_bytes // (1024 * 1024)} MiB", file=name, field=field)
    try:
        with open(path, "rb") as f:  # a buffer of the file's size, not of the limit
            data = f.read(min(st.st_size, max_bytes) + 1)
            if len(data) > st.st_size:  # it grew since: read on, up to the limit
                data += f.read(max_bytes + 1 - len(data))
    except OSError as e:
        raise InputError(f"cannot read: {e.strerror}", file=name, field=field) from None
    if len(data) > max_bytes:
        raise InputError(f"cannot read: larger than {max_bytes // (1024 * 1024)} MiB", file=name, field=field)
    return data


#: Byte-order marks of the encodings a text input may not be in, by name.
_OTHER_BOMS = (
    (b"\x00\x00\xfe\xff", "UTF-32"),
    (b"\xff\xfe\x00\x00", "UTF-32"),
    (b"\xfe\xff", "UTF-16"),
    (b"\xff\xfe", "UTF-16"),
)
UTF8_BOM = b"\xef\xbb\xbf"


def decode_text(data: bytes, file: str | None = None, field: str | None = None) -> str:
    """The one decoding of every text input: UTF-8, with or without the byte-order
    mark that spreadsheets and Windows editors write (dropped). ``InputError`` naming
    the first byte that is not UTF-8, or the encoding whose mark the file starts with."""
    if data.startswith(UTF8_BOM):
        data = data[len(UTF8_BOM) :]
    else:
        for bom, name in _OTHER_BOMS:
            if data.startswith(bom):
                raise InputError(f"a {name} text file: save it as UTF-8", file=file, field=field)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"not a UTF-8 text file (byte {e.start})", file=file, field=field) from None


def read_text(path, *, max_bytes: int = DEFAULT_MAX_BYTES, field: str | None = None) -> str:
    """``read_bytes`` decoded by ``decode_text``."""
    return decode_text(read_bytes(path, max_bytes=max_bytes, field=field), str(path), field)


# --------------------------------------------------------------------------- output checks


def _error(path, message: str) -> InputError:
    return InputError(message, file=str(path) or None, field="--out")


def _writable_ancestor(path, folder: Path) -> None:
    existing = folder.absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise _error(path, f"cannot write: {str(existing)!r} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise _error(path, "cannot write: permission denied")


def _output_status(path) -> tuple[Path, os.stat_result | None]:
    """``path`` as a ``Path`` and its ``lstat`` (``None`` if absent); an empty or
    unreadable path is an error."""
    if str(path) == "":
        raise _error(path, "empty path")
    p = Path(path)
    try:
        return p, os.lstat(p)
    except FileNotFoundError:
        return p, None
    except OSError as e:
        raise _error(path, f"cannot write: {e.strerror}") from None


def check_output_file(path, *, parents: bool = False) -> Path:
    """``path`` can take a new file: it is absent or a regular file (not a symlink,
    device, FIFO or folder), in a writable folder (with ``parents``: or in a folder
    that can be created). Returns it as a ``Path``."""
    p, st = _output_status(path)
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise _error(path, "cannot write: it is a symbolic link; give a regular file")
        if stat.S_ISDIR(st.st_mode):
            raise _error(path, "cannot write: it is a folder; give a file")
        if not stat.S_ISREG(st.st_mode):
            raise _error(path, "cannot write: not a regular file (a device, FIFO or socket)")
    folder = p.parent if str(p.parent) else Path(".")
    if parents and not folder.exists():
        _writable_ancestor(path, folder)
        return p
    if not folder.is_dir():
        raise _error(path, f"cannot write: no folder {str(folder)!r}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise _error(path, "cannot write: permission denied")
    return p


def check_output_dir(path, names=None) -> Path:
    """``path`` can take a folder of outputs: absent (its parent is created when the
    outputs are written) or a real folder (not a symlink) in a writable parent.
    ``names``: the files the command writes; an existing folder holding anything else
    is refused, since committing the new set replaces the whole folder."""
    p, st = _output_status(path)
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise _error(path, "cannot write: it is a symbolic link; give a real folder")
        if not stat.S_ISDIR(st.st_mode):
            raise _error(path, "cannot write: it exists and is not a folder")
        if names is not None:
            try:
                other = sorted(set(os.listdir(p)) - set(names))
            except OSError as e:
                raise _error(path, f"cannot read the folder: {e.strerror}") from None
            if other:
                raise _error(
                    path,
                    f"cannot write: the folder holds files this command does not write (e.g. {other[0]!r}); "
                    "give a new folder or one holding only this command's outputs",
                )
    _writable_ancestor(path, p.absolute().parent)
    return p


# --------------------------------------------------------------------------- writing


def _tmp_name(target: Path, tag: str, suffix: str = "") -> Path:
    return target.parent / f".{target.name}.{tag}.{os.getpid()}.{secrets.token_hex(4)}{suffix}"


def _write_all(f, data: str | bytes) -> None:
    """Every output file's content goes to disk here (written, flushed, synced): the one
    step a full disk fails (``tests/evaluation/test_outputs.py`` makes it fail)."""
    f.write(data)
    f.flush()
    os.fsync(f.fileno())


def write_file(path, data: str | bytes, *, parents: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (module doc); the umask sets the mode.
    ``parents``: create missing folders."""
    target = check_output_file(path, parents=parents)
    if parents:
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise _error(path, f"cannot write: {e.strerror}") from None
    tmp = _tmp_name(target, "tmp")
    mode = "wb" if isinstance(data, bytes) else "w"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as e:
        raise _error(path, f"cannot write: {e.strerror}") from None
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8"})) as f:
            _write_all(f, data)
        os.replace(tmp, target)
    except BaseException as e:
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise _error(path, f"cannot write: {e.strerror}") from None
        raise


def append_file(path, data: str | bytes) -> None:
    """Add ``data`` (UTF-8 if text) to the end of the regular file ``path``, synced, whole
    or not at all: on a failure (a full disk, after part of it went in) the file is cut
    back to its size before, so a reader never finds a torn record (a sweep's rows)."""
    data = data.encode("utf-8") if isinstance(data, str) else data
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    except OSError as e:
        raise _error(path, f"cannot write: {e.strerror}") from None
    size = os.fstat(fd).st_size
    try:
        with os.fdopen(fd, "ab") as f:
            _write_all(f, data)
    except OSError as e:  # closing flushed what the failed write left in the buffer: cut it off
        try:
            os.truncate(path, size)
        except OSError:
            pass
        raise _error(path, f"cannot write: {e.strerror}") from None


def truncate_file(path, size: int) -> None:
    """Cut the file ``path`` to ``size`` bytes, synced (a torn end dropped)."""
    try:
        with open(path, "r+b") as f:
            f.truncate(size)
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:
        raise _error(path, f"cannot write: {e.strerror}") from None


def save_figure(fig, path, dpi: int = 150) -> None:
    """A matplotlib figure as PNG, written atomically (``write_file``; missing
    folders are created)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    write_file(path, buf.getvalue(), parents=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
#: Environment variables of the test-only hook (module doc).
KILL_AT_ENV, NO_EXCHANGE_ENV = "JAXPLACE_TEST_KILL_AT", "JAXPLACE_TEST_NO_EXCHANGE"


def _kill_point(name: str) -> None:
    """The test-only hook (module doc): die here if asked to."""
    if os.environ.get(KILL_AT_ENV) == name:
        os.kill(os.getpid(), signal.SIGKILL)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where unsupported."""
    if os.environ.get(NO_EXCHANGE_ENV) == "1":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: no exchange on this system
        return False
    raise OSError(err, os.strerror(err))


def _leftovers(target: Path) -> list[Path]:
    prefix = f".{target.name}."
    try:
        return [p for p in target.parent.iterdir() if p.name.startswith(prefix) and p.name.endswith(".part")]
    except OSError:
        return []


def recover_folder(target) -> None:
    """Undo what a killed ``write_folder`` left: a set renamed aside comes back if
    the target is missing; other temporaries are removed."""
    target = Path(target)
    for p in _leftovers(target):
        if ".old." in p.name and not target.exists():
            os.rename(p, target)
    for p in _leftovers(target):
        shutil.rmtree(p, ignore_errors=True)


def write_folder(out, files: dict[str, str | bytes], names=None) -> None:
    """Commit ``files`` (name -> content) as the whole content of folder ``out``
    (module doc): after it returns, ``out`` holds exactly these files. ``names``
    (default: the names of ``files``): what an existing ``out`` may hold."""
    target = check_output_dir(out, list(files) if names is None else names)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        recover_folder(target)
        new = _tmp_name(target, "new", ".part")
        new.mkdir()
    except OSError as e:
        raise _error(out, f"cannot write: {e.strerror}") from None
    try:
        for name, data in files.items():
            if "/" in name or name in ("", ".", ".."):
                raise ValueError(f"write_folder: bad file name {name!r}")
            mode = "wb" if isinstance(data, bytes) else "w"
            with open(new / name, mode, **({} if mode == "wb" else {"encoding": "utf-8"})) as f:
                _write_all(f, data)
        os.chmod(new, 0o777 & ~_umask())
        _kill_point("written")
        if not target.exists():
            os.rename(new, target)
            return
        if _exchange(new, target):
            _kill_point("committed")
            shutil.rmtree(new, ignore_errors=True)  # the old set, now under the temporary name
            return
        old = _tmp_name(target, "old", ".part")
        os.rename(target, old)
        _kill_point("aside")
        os.rename(new, target)
        _kill_point("committed")
        shutil.rmtree(old, ignore_errors=True)
    except OSError as e:
        shutil.rmtree(new, ignore_errors=True)
        raise _error(out, f"cannot write: {e.strerror}") from None
    except BaseException:
        shutil.rmtree(new, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# --------------------------------------------------------------------------- one run per target


def lock_path(out) -> str:
    """The lock of a run writing ``out``."""
    return f"{str(out).rstrip('/')}.lock"


def _holder(text: str) -> tuple[int, str, float] | None:
    parts = text.split()
    try:
        return int(parts[0]), parts[1], float(parts[2])
    except (IndexError, ValueError):
        return None


def _alive(pid: int, host: str) -> bool:
    """Whether the process that wrote a lock may still run (another host's: assumed)."""
    if host != socket.gethostname() or pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)  # no signal sent: only whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        pass
    return True


def _take(path: str, mine: str, out) -> None:
    for _ in range(4):
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            try:
                with open(path, encoding="utf-8", errors="replace") as f:
                    held = f.read(200)
            except FileNotFoundError:
                continue  # released meanwhile
            except OSError as e:
                raise _error(out, f"cannot read the lock {path}: {e.strerror}") from None
            who = _holder(held)
            if who is None or _alive(who[0], who[1]):
                since = ""
                if who is not None:
                    started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(who[2]))
                    since = f" (process {who[0]} on {who[1]}, since {started})"
                raise _error(
                    out,
                    f"another run{since} is writing here: wait for it or choose another --out "
                    f"(delete {path} if no run is going on)",
                ) from None
            aside = f"{path}.stale.{os.getpid()}"  # a killed run's: move it aside (one taker wins), then retry
            try:
                os.rename(path, aside)
            except FileNotFoundError:
                continue
            with open(aside, encoding="utf-8", errors="replace") as f:
                moved = f.read(200)
            if moved != held:  # another run took it over first and this is its fresh lock: give it back
                os.rename(aside, path)
                continue
            os.remove(aside)
            continue
        except OSError as e:
            raise _error(out, f"cannot write the lock {path}: {e.strerror}") from None
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(mine)
        return
    raise _error(out, f"cannot take the lock {path}: other runs keep taking it")


@contextlib.contextmanager
def output_lock(out):
    """Hold ``OUT.lock`` (this process's id, host and start time) while the body writes
    ``out``: a second run into ``out`` raises ``InputError`` naming the holder, and a
    lock whose process is gone (killed, on this host) is taken over. Released (deleted)
    when the body ends, however it ends."""
    path = lock_path(out)
    mine = f"{os.getpid()} {socket.gethostname()} {time.time():.0f}\n"
    _take(path, mine, out)
    try:
        yield path
    finally:
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                ours = f.read(200) == mine
            if ours:
                os.remove(path)
        except OSError:
            pass


__all__ = [
    "DEFAULT_MAX_BYTES",
    "UTF8_BOM",
    "append_file",
    "check_output_dir",
    "check_output_file",
    "decode_text",
    "lock_path",
    "output_lock",
    "read_bytes",
    "read_text",
    "recover_folder",
    "save_figure",
    "truncate_file",
    "write_file",
    "write_folder",
]
