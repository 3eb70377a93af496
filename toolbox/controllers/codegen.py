"""C code generation of CasADi Functions, with an on-disk cache and a VM fallback.

A CasADi ``Function`` evaluated by its virtual machine costs about 20 us per
NMPC cost evaluation; the same function generated as C and compiled with gcc
costs about 4 us (docs/performance.md). :func:`compile_function` returns such
a compiled copy. The shared library is cached on disk under a key made of the
generated source, the compiler, its flags and the CasADi version, so that a
controller built again (another run, the test suite, CI) loads it in
milliseconds instead of compiling again.

Environment variables
---------------------
``FTNMPC_CACHE``
    Cache folder (default ``~/.cache/ftnmpc``).
``FTNMPC_COMPILE``
    ``0`` disables compilation everywhere (the VM is used).
``CC``
    C compiler (default: ``gcc``, else ``cc``, from ``PATH``).

Without a working compiler the function itself is returned and a warning is
logged; nothing ever raises because of the compiler.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

DEFAULT_FLAGS: tuple[str, ...] = ("-O1",)
"""Compiler flags. ``-O1`` compiles the N = 15 cost in about 1.5 s and runs as
fast as ``-O3`` (measured, docs/performance.md)."""

FAST_FLAGS: tuple[str, ...] = ("-O2",)
"""Flags for the small looped functions (Gauss-Newton sensitivities, adaptive replay):
``-O2`` runs them 1.7 to 1.9x faster than ``-O1`` and still compiles in about 1 s."""

_COMPILE_TIMEOUT_S = 300.0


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


def compile_function(
    function: ca.Function,
    flags: tuple[str, ...] = DEFAULT_FLAGS,
    directory: str | Path | None = None,
    options: dict | None = None,
) -> ca.Function:
    """A C-compiled copy of ``function``, from the cache if it was compiled before.

    Parameters
    ----------
    function : casadi.Function
        Function to compile (SX functions give the fastest code).
    flags : tuple of str
        Optimization flags passed to the compiler.
    directory : path, optional
        Cache folder; :func:`cache_dir` by default.
    options : dict, optional
        Options of the loaded ``casadi.external`` (for example ``enable_fd``).

    Returns
    -------
    casadi.Function
        The compiled function (same name, inputs and outputs), or ``function``
        itself when compilation is disabled, no compiler is found, or
        compiling or loading fails (a warning is logged).
    """
    if not compilation_enabled():
        return function
    compiler = find_compiler()
    if compiler is None:
        log.warning(
            "no C compiler found ($CC, gcc, cc): %s runs on CasADi's virtual machine (slower)",
            function.name(),
        )
        return function
    try:
        library = _build(function, compiler, tuple(flags), Path(directory or cache_dir()))
        return ca.external(function.name(), str(library), dict(options or {}))
    except (OSError, RuntimeError, subprocess.SubprocessError) as err:
        log.warning(
            "compiling %s failed (%s): it runs on CasADi's virtual machine (slower)",
            function.name(),
            str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__,
        )
        return function


def library_path(
    function: ca.Function, flags: tuple[str, ...] = DEFAULT_FLAGS, directory=None
) -> Path:
    """Where the compiled ``function`` is (or would be) cached."""
    compiler = find_compiler() or "cc"
    source = _source(function)
    return Path(directory or cache_dir()) / (_key(source, compiler, flags) + _suffix())


def _source(function: ca.Function) -> str:
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    return generator.dump()


def _key(source: str, compiler: str, flags: tuple[str, ...]) -> str:
    digest = hashlib.sha256()
    for part in (source, Path(compiler).name, " ".join(flags), ca.__version__):
        digest.update(part.encode())
        digest.update(b"\0")
    return digest.hexdigest()[:32]


def _build(function: ca.Function, compiler: str, flags: tuple[str, ...], directory: Path) -> Path:
    source = _source(function)
    name = _key(source, compiler, flags)
    library = directory / (name + _suffix())
    if library.is_file():
        log.debug("compiled %s found in cache: %s", function.name(), library)
        return library
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        c_file = Path(tmp) / f"{name}.c"
        c_file.write_text(source)
        out = Path(tmp) / library.name
        command = [compiler, *flags, "-shared", "-fPIC", str(c_file), "-o", str(out), "-lm"]
        log.info("compiling %s: %s", function.name(), " ".join(command))
        done = subprocess.run(
            command, capture_output=True, text=True, timeout=_COMPILE_TIMEOUT_S, check=False
        )
        if done.returncode != 0:
            raise RuntimeError(f"{Path(compiler).name} exited {done.returncode}: {done.stderr}")
        os.replace(out, library)  # atomic: concurrent builds of the same key are harmless
    return library
