"""C code generation of CasADi Functions, with an on-disk cache and a VM fallback.

A CasADi ``Function`` evaluated by its virtual machine costs about 20 us per
NMPC cost evaluation; the same function generated as C and compiled with gcc
costs about 4 us (docs/performance.md). :func:`compile_function` returns such
a compiled copy. The shared library is cached on disk under a key made of the
generated source, the compiler (name and ``--version``), its flags, the CasADi
version and the platform, so that a controller built again (another run, the
test suite, CI) loads it in milliseconds instead of compiling again.

The cache looks after itself:

- a cached library that does not load (truncated, built elsewhere) is removed
  and compiled once more;
- after the first build of a process, ``.build-*`` folders left by a killed
  build (older than 10 minutes, longer than any build may take) are removed
  and the least recently used libraries are evicted down to the size bound;
- a cache folder that another user could write to (group or other write bit,
  or another owner) is never loaded from: a warning is logged and the process
  compiles into a private temporary folder instead (removed at exit). A new
  cache folder is created with mode 0o700.

Environment variables
---------------------
``FTNMPC_CACHE``
    Cache folder (default ``~/.cache/ftnmpc``).
``FTNMPC_CACHE_MAX_MB``
    Size bound of the cache, megabytes (10**6 bytes, default 500).
``FTNMPC_COMPILE``
    ``0`` disables compilation everywhere (the VM is used).
``CC``
    C compiler (default: ``gcc``, else ``cc``, from ``PATH``).

Without a working compiler the function itself is returned and a warning is
logged; nothing ever raises because of the compiler or the cache.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import logging
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

DEFAULT_FLAGS: tuple[str, ...] = ("-O1",)
"""Compiler flags. ``-O1`` compiles the N = 15 cost in about 1.5 s and runs as
fast as ``-O3`` (measured, docs/performance.md)."""

FAST_FLAGS: tuple[str, ...] = ("-O2",)
"""Flags for the small looped functions (Gauss-Newton sensitivities, adaptive replay):
``-O2`` runs them 1.7 to 1.9x faster than ``-O1`` and still compiles in about 1 s."""

LARGE_FLAGS: tuple[str, ...] = ("-O0",)
"""Flags for a function of more than :data:`LARGE_INSTRUCTIONS` instructions (a 6- or
7-joint arm's dynamics over the horizon): gcc's optimizer is superlinear in the size of
one generated function, ``-O0`` compiles it in a fraction of the time."""

LARGE_INSTRUCTIONS = 50_000

HOT_FLAGS: tuple[str, ...] = ("-O1", "-fgcse")
"""Flags for a large function that a real-time step runs in every sample (``hot``: the
real-time iteration's Gauss-Newton function, its stage called 15 times per sample; the
EKF's step; the momentum observer's sample), up to :data:`HOT_INSTRUCTIONS` in its
largest body. ``-O1`` with global common-subexpression elimination runs the UR5's
Gauss-Newton function (109,165 instructions) as fast as ``-O2``, 4.3x faster than
``-O0``, for 3.3x the ``-O0`` compile time where ``-O2`` takes 6.5x. Its machine code is
also 2.5 times smaller than ``-O0``'s, which keeps a closed loop's code in the caches:
a 7-joint arm's EKF step at ``-O0`` (7.5 MB of code) took 0.5 to 4.4 ms per sample in
the loop against 0.35 ms called repeatedly (docs/robots.md)."""

HOT_INSTRUCTIONS = 350_000
"""Above this, even a ``hot`` function gets :data:`LARGE_FLAGS`."""

_COMPILE_TIMEOUT_S = 300.0
_STALE_BUILD_S = 600.0  # > _COMPILE_TIMEOUT_S: a live build's folder is never this old
_DEFAULT_MAX_MB = 500.0
_LIBRARY_NAME = re.compile(r"[0-9a-f]{32}\.(so|dll)")  # only our own files are evicted

_done: set[tuple[str, str]] = set()  # (task, folder) done once in this process
_private: list[Path] = []  # this process's private fallback folder, once made


def cache_dir() -> Path:
    """Folder of the compiled functions: ``$FTNMPC_CACHE`` or ``~/.cache/ftnmpc``."""
    env = os.environ.get("FTNMPC_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "ftnmpc"


def compilation_enabled() -> bool:
    """False when ``FTNMPC_COMPILE`` is ``0``, ``false``, ``no`` or ``off``."""
    return os.environ.get("FTNMPC_COMPILE", "1").strip().lower() not in ("0", "false", "no", "off")


def find_compiler() -> str | None:
    """Path of the C compiler (``$CC``, ``gcc`` or ``cc``), or None."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["gcc", "cc"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    return None


def _suffix() -> str:
    return ".dll" if sys.platform == "win32" else ".so"


def largest_body(function: ca.Function) -> int:
    """Instructions of the largest SX function the generated C code holds: the function
    itself, or the largest one an MX function calls (a prediction step with its
    Jacobians, called over the horizon), which sets how long gcc's optimizer takes."""
    bodies = [function, *function.find_functions()] if function.is_a("MXFunction") else [function]
    return max((f.n_instructions() for f in bodies if f.is_a("SXFunction")), default=0)


def flags_for(instructions: int, flags: tuple[str, ...], hot: bool = False) -> tuple[str, ...]:
    """The compiler flags of a function whose largest SX body has ``instructions``:
    ``flags`` up to :data:`LARGE_INSTRUCTIONS`; above, :data:`HOT_FLAGS` for a ``hot``
    function up to :data:`HOT_INSTRUCTIONS`, else :data:`LARGE_FLAGS`."""
    if instructions <= LARGE_INSTRUCTIONS:
        return flags
    return HOT_FLAGS if hot and instructions <= HOT_INSTRUCTIONS else LARGE_FLAGS


def compile_function(
    function: ca.Function,
    flags: tuple[str, ...] = DEFAULT_FLAGS,
    directory: str | Path | None = None,
    options: dict | None = None,
    hot: bool = False,
) -> ca.Function:
    """A C-compiled copy of ``function``, from the cache if it was compiled before.

    Parameters
    ----------
    function : casadi.Function
        Function to compile (SX functions give the fastest code).
    flags : tuple of str
        Optimization flags passed to the compiler.
    directory : path, optional
        Cache folder; :func:`cache_dir` by default. If other users can write
        to it, a private temporary folder is used instead (a warning is logged).
    options : dict, optional
        Options of the loaded ``casadi.external`` (for example ``enable_fd``).
    hot : bool
        The function is where a real-time step spends its CPU: above
        :data:`LARGE_INSTRUCTIONS` in its largest body (:func:`largest_body`) it gets
        :data:`HOT_FLAGS` up to :data:`HOT_INSTRUCTIONS`, :data:`LARGE_FLAGS` above
        (any other function gets :data:`LARGE_FLAGS` above :data:`LARGE_INSTRUCTIONS`).

    Returns
    -------
    casadi.Function
        The compiled function (same name, inputs and outputs), or ``function``
        itself when compilation is disabled, no compiler is found, or
        compiling or loading fails (a warning is logged).
    """
    start = time.perf_counter()
    flags = flags_for(largest_body(function), tuple(flags), hot)
    if not compilation_enabled():
        _record(function, start, "disabled")
        return function
    compiler = find_compiler()
    if compiler is None:
        log.warning(
            "no C compiler found ($CC, gcc, cc): %s runs on CasADi's virtual machine (slower)",
            function.name(),
        )
        _record(function, start, "vm", "no C compiler found")
        return function
    try:
        folder = _trusted_folder(Path(directory or cache_dir()))
        loaded, cached = _compile_and_load(
            function, compiler, tuple(flags), folder, dict(options or {})
        )
    except (OSError, RuntimeError, subprocess.SubprocessError) as err:
        log.warning(
            "compiling %s failed (%s): it runs on CasADi's virtual machine (slower)",
            function.name(),
            _reason(err),
        )
        _record(function, start, "vm", _reason(err))
        return function
    _record(function, start, "cached" if cached else "compiled", flags=flags)
    return loaded


def library_path(
    function: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS, directory=None
) -> Path:
    """Where the compiled ``function`` is (or would be) cached in a trusted folder."""
    compiler = find_compiler() or "cc"
    source = _source(function)
    return Path(directory or cache_dir()) / (_key(source, compiler, flags) + _suffix())


def _source(function: ca.Function) -> str:
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    return generator.dump()


@functools.cache
def _compiler_version(compiler: str) -> str:
    """First line of ``compiler --version`` (asked once per process), or ``unknown``."""
    try:
        done = subprocess.run(
            [compiler, "--version"], capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    lines = (done.stdout or "").strip().splitlines()
    return lines[0].strip() if done.returncode == 0 and lines else "unknown"


def _key(source: str, compiler: str, flags: tuple[str, ...]) -> str:
    """32 hex digits naming the library of ``source`` built by ``compiler`` with ``flags``."""
    parts = (
        source,
        Path(compiler).name,
        _compiler_version(compiler),
        " ".join(flags),
        ca.__version__,
        sys.platform,
        platform.machine(),
    )
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:32]


def _compile_and_load(
    function: ca.Function, compiler: str, flags: tuple[str, ...], folder: Path, options: dict
) -> tuple[ca.Function, bool]:
    """Load the cached library of ``function`` (and whether it was cached), building it
    first if it is missing.

    A cached library that fails to load is removed and built once more; a
    library that fails to load right after its build raises (RuntimeError).
    """
    source = _source(function)
    library = folder / (_key(source, compiler, flags) + _suffix())
    cached = library.is_file()
    if not cached:
        _build(function.name(), source, compiler, flags, library)
        _tidy(folder, keep=library)
    try:
        loaded = ca.external(function.name(), str(library), options)
    except RuntimeError as err:
        if not cached:
            raise
        log.warning(
            "cached %s of %s does not load (%s): removing it and compiling again",
            library,
            function.name(),
            _reason(err),
        )
        library.unlink(missing_ok=True)
        _build(function.name(), source, compiler, flags, library)
        return ca.external(function.name(), str(library), options), False
    log.debug("compiled %s loaded from %s", function.name(), library)
    if cached:
        _touch(library)
    return loaded, cached


def _build(name: str, source: str, compiler: str, flags: tuple[str, ...], library: Path) -> None:
    """Compile ``source`` into ``library`` (in a ``.build-*`` folder, renamed into place)."""
    with tempfile.TemporaryDirectory(dir=library.parent, prefix=".build-") as tmp:
        c_file = Path(tmp) / (library.stem + ".c")
        c_file.write_text(source)
        out = Path(tmp) / library.name
        command = [compiler, *flags, "-shared", "-fPIC", str(c_file), "-o", str(out), "-lm"]
        log.info("compiling %s: %s", name, " ".join(command))
        done = _run_compiler(command)
        if done.returncode != 0:
            raise RuntimeError(f"{Path(compiler).name} exited {done.returncode}: {done.stderr}")
        os.replace(out, library)  # atomic: concurrent builds of the same key are harmless


def _run_compiler(command: list[str]) -> subprocess.CompletedProcess:
    """Run the compiler in its own process group, so that on a timeout the compiler
    proper (``cc1``) is ended with the driver; TimeoutExpired after :data:`_COMPILE_TIMEOUT_S`."""
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        stdout, stderr = process.communicate(timeout=_COMPILE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.communicate()
        raise
    return subprocess.CompletedProcess(command, process.returncode, stdout, stderr)


def _reason(err: BaseException) -> str:
    """One line of ``err`` for a warning: the loader's own error if CasADi reports one."""
    lines = [line.strip() for line in str(err).strip().splitlines() if line.strip()]
    for line in lines:
        if line.startswith("Error code: /") and "No such file" not in line:
            return line.removeprefix("Error code: ")
    return lines[-1] if lines else type(err).__name__


def _touch(library: Path) -> None:
    """Mark ``library`` as recently used (its mtime orders the eviction)."""
    try:
        os.utime(library)
    except OSError:
        pass


def _trusted_folder(folder: Path) -> Path:
    """``folder`` (created with mode 0o700 if missing) if only this user can write to it.

    Otherwise a warning is logged (once per folder and process) and this
    process's private temporary folder is returned instead.
    """
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    problem = _untrusted_because(folder)
    if problem is None:
        return folder
    private = _private_folder()
    if ("warn", str(folder)) not in _done:
        _done.add(("warn", str(folder)))
        log.warning(
            "cache folder %s is %s: another user could plant a library there, so it is not "
            "used; compiling into the private folder %s for this process instead "
            "(fix: chmod 700 the folder, or set FTNMPC_CACHE to a folder of your own)",
            folder,
            problem,
            private,
        )
    return private


def _untrusted_because(folder: Path) -> str | None:
    """Why another user could write to ``folder``, or None (always None on Windows)."""
    if not hasattr(os, "getuid"):
        return None  # Windows: access goes by ACLs, not by mode bits
    status = folder.stat()
    if status.st_uid != os.getuid():
        return f"owned by user id {status.st_uid}, not by this user ({os.getuid()})"
    if status.st_mode & 0o022:
        return f"writable by group or others (mode {oct(status.st_mode & 0o777)})"
    return None


def _private_folder() -> Path:
    """A temporary folder of this process (mode 0o700), removed when it exits."""
    if not _private:
        path = Path(tempfile.mkdtemp(prefix="ftnmpc-"))
        atexit.register(shutil.rmtree, path, ignore_errors=True)
        _private.append(path)
    return _private[0]


def _cache_limit_mb() -> float:
    """Size bound of the cache, MB: ``$FTNMPC_CACHE_MAX_MB`` (a number >= 0) or 500."""
    text = os.environ.get("FTNMPC_CACHE_MAX_MB", "").strip()
    if not text:
        return _DEFAULT_MAX_MB
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0.0:  # also NaN
        log.warning(
            "FTNMPC_CACHE_MAX_MB=%r is not a size in MB (a number >= 0): using %g",
            text,
            _DEFAULT_MAX_MB,
        )
        return _DEFAULT_MAX_MB
    return value


def _tidy(folder: Path, keep: Path) -> None:
    """Once per folder and process: drop stale build folders, evict down to the bound."""
    if ("tidy", str(folder)) in _done:
        return
    _done.add(("tidy", str(folder)))
    now = time.time()
    for build in folder.glob(".build-*"):
        try:
            if build.is_dir() and now - build.stat().st_mtime > _STALE_BUILD_S:
                shutil.rmtree(build)
                log.info("removed the leftover build folder %s", build)
        except OSError:
            pass  # removed meanwhile by another process
    _evict(folder, keep, _cache_limit_mb() * 1e6)


def _evict(folder: Path, keep: Path, limit_bytes: float) -> None:
    """Remove the least recently used libraries (by mtime) of ``folder`` but ``keep``
    until the libraries take at most ``limit_bytes``."""
    libraries = []
    for path in folder.iterdir():
        if not _LIBRARY_NAME.fullmatch(path.name):
            continue
        try:
            status = path.stat()
        except OSError:
            continue
        libraries.append((status.st_mtime, status.st_size, path))
    total = sum(size for _, size, _ in libraries)
    for _, size, path in sorted(libraries):
        if total <= limit_bytes:
            break
        if path == keep:
            continue
        try:
            path.unlink()
        except OSError:
            continue
        total -= size
        log.info("evicted %s from the compile cache (bound %.0f MB)", path, limit_bytes / 1e6)


_recordings: list[tuple[list[dict], Callable | None]] = []  # the open recording() blocks


@contextmanager
def recording(on_record: Callable[[dict], None] | None = None) -> Iterator[list[dict]]:
    """Collect what :func:`compile_function` does inside the block.

    ``on_record``: called with each record as it comes (a progress display).

    Yields a list that receives one dict per call: ``function`` (name),
    ``seconds`` (wall time of the call), ``outcome`` (``compiled``, ``cached``,
    ``disabled`` or ``vm``: it runs on CasADi's virtual machine), the compiler
    ``flags`` and, for ``vm``, the ``reason``.
    """
    records: list[dict] = []
    entry = (records, on_record)
    _recordings.append(entry)
    try:
        yield records
    finally:
        _recordings.remove(entry)


def _record(function: ca.Function, start: float, outcome: str, reason=None, flags=None):
    entry = {"function": function.name(), "seconds": time.perf_counter() - start}
    entry["outcome"] = outcome
    if flags is not None:
        entry["flags"] = " ".join(flags)
    if reason is not None:
        entry["reason"] = reason
    for records, on_record in _recordings:
        records.append(entry)
        if on_record is not None:
            on_record(entry)
