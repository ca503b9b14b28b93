"""The jump kernel compiled ahead of time: kernel.jump_batch_serial as an extension module that a sweep
imports without numba.

numba's start-up (its import, and scipy.linalg, which it loads to look for BLAS) costs a short sweep
more than its jumps. So the first sweep builds, in a subprocess, an extension module of the very
functions kernel.py holds (numba.pycc compiles kernel.jump_batch_serial with its own options:
error_model "numpy", the GIL released; for this CPU, as the JIT kernel is), and later processes
import that module directly. The results are the JIT kernel's bit for bit (tests/test_sim_compiled.py).

The module lives in a per-user cache folder ($HOPSTUDY_KERNEL_CACHE, else $NUMBA_CACHE_DIR/hopstudy,
else $XDG_CACHE_HOME/hopstudy or ~/.cache/hopstudy) under a name keyed by the SHA-256 of kernel.py,
layout.py and this file, numba's version file, numpy's version, the interpreter's extension suffix
and the CPU's model and features: an edited kernel, another numba, numpy or Python, or another CPU
under a shared home folder builds a new one. It is written under a temporary name and renamed into
place. When it is missing and cannot be built (no C compiler, say; the reason is kept in NAME.failed
and not tried again for that key), cannot be loaded, or HOPSTUDY_KERNEL=jit is set, the sweep runs
numba's JIT kernel; either way the log says which kernel ran and why.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

HERE = Path(__file__).resolve().parent
# What the compiled module is made of: the kernel, its interface, and how it is built (this file).
SOURCES = (HERE / "kernel.py", HERE / "layout.py", Path(__file__).resolve())
EXPORTED = "jump_batch_serial"
SIGNATURE = "f8[:,::1](f8[:,::1], b1)"
BUILD_TIMEOUT_S = 600.0
# A build lock older than this is left over from a build that died.
STALE_LOCK_S = 900.0

BatchFn = Callable[[np.ndarray, bool], np.ndarray]
_loaded: dict[str, BatchFn | None] = {}


def cache_dir() -> Path:
    """The per-user folder of compiled kernels."""
    for variable, sub in (("HOPSTUDY_KERNEL_CACHE", ""), ("NUMBA_CACHE_DIR", "hopstudy")):
        value = os.environ.get(variable)
        if value:
            return Path(value) / sub if sub else Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hopstudy"


def _numba_stamp() -> bytes:
    """numba's version file (version and revision), read without importing numba."""
    spec = importlib.util.find_spec("numba")
    if spec is None or spec.origin is None:
        return b"no numba"
    version_file = Path(spec.origin).with_name("_version.py")
    return version_file.read_bytes() if version_file.is_file() else spec.origin.encode()


def _cpu_stamp() -> bytes:
    """This CPU's model and features (Linux: the first processor of /proc/cpuinfo); empty where they
    cannot be read cheaply, and then the module is built for the platform's generic CPU."""
    try:
        with open("/proc/cpuinfo", "rb") as handle:
            first = handle.read(1 << 16).split(b"\n\n", 1)[0]
    except OSError:
        return b""
    keys = (b"vendor_id", b"model name", b"flags", b"Features", b"CPU implementer", b"CPU part")
    return b"\n".join(line for line in first.splitlines() if line.split(b":", 1)[0].strip() in keys)


def module_name() -> str:
    """The compiled module's name for this kernel, numba, numpy, interpreter and CPU."""
    digest = hashlib.sha256()
    for path in SOURCES:
        digest.update(path.read_bytes())
    digest.update(_cpu_stamp())
    digest.update(_numba_stamp())
    digest.update(np.__version__.encode())
    digest.update(importlib.machinery.EXTENSION_SUFFIXES[0].encode())
    return "hopstudy_kernel_" + digest.hexdigest()[:20]


def module_path(name: str | None = None) -> Path:
    name = name or module_name()
    return cache_dir() / (name + importlib.machinery.EXTENSION_SUFFIXES[0])


def _load(path: Path, name: str) -> BatchFn:
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return getattr(module, EXPORTED)


def jump_batch(build: bool = True) -> BatchFn | None:
    """The compiled kernel.jump_batch_serial (it releases the GIL), built first if it is missing and
    `build`; None when the JIT kernel is to run (the log says why)."""
    if os.environ.get("HOPSTUDY_KERNEL", "").strip().lower() == "jit":
        log.info("HOPSTUDY_KERNEL=jit: the sweep runs numba's JIT kernel")
        return None
    name = module_name()
    if name in _loaded:
        return _loaded[name]
    path = module_path(name)
    if not path.is_file() and build:
        build_module(name)
    fn = None
    if path.is_file():
        try:
            fn = _load(path, name)
            log.info("the sweep runs the compiled kernel %s", path)
        except (ImportError, OSError, AttributeError) as exc:
            log.warning("compiled kernel %s does not load (%s); the sweep runs numba's JIT kernel", path, exc)
    else:
        log.info("no compiled kernel at %s; the sweep runs numba's JIT kernel", path)
    _loaded[name] = fn
    return fn


def build_module(name: str | None = None) -> Path | None:
    """Build the compiled kernel `name` (default: the current one) into the cache folder, in a
    subprocess with a numba cache of its own; returns its path, or None when it failed before (see
    NAME.failed), fails now, or another process is building it."""
    import subprocess
    import tempfile

    name = name or module_name()
    folder = cache_dir()
    target = module_path(name)
    failed = folder / (name + ".failed")
    if failed.is_file():
        log.info("compiled kernel %s failed to build before (see %s)", name, failed)
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = _take_lock(folder / (name + ".lock"))
    except OSError as exc:
        log.warning("cannot build the compiled kernel in %s: %s", folder, exc)
        return None
    if lock is None:
        log.info("another process is building the compiled kernel %s", name)
        return None
    try:
        with tempfile.TemporaryDirectory(prefix=f".{name}-", dir=folder) as tmp:
            env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache"),
                   "PYTHONPATH": os.pathsep.join([str(HERE.parents[1]), os.environ.get("PYTHONPATH", "")])}
            code = f"from hopstudy.sim.compiled import _build_here; _build_here({name!r}, {tmp!r})"
            t0 = time.perf_counter()
            try:
                run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                     timeout=BUILD_TIMEOUT_S, check=False)
                reason = None if run.returncode == 0 else (run.stderr or run.stdout).strip()[-4000:]
            except (OSError, subprocess.TimeoutExpired) as exc:
                reason = f"{type(exc).__name__}: {exc}"
            built = Path(tmp) / target.name
            if reason is None and not built.is_file():
                reason = f"the build made no {target.name}"
            if reason is not None:
                failed.write_text(reason + "\n", encoding="utf-8")
                log.warning("could not build the compiled kernel (reason in %s); sweeps run numba's JIT kernel",
                            failed)
                return None
            os.replace(built, target)
        log.info("built the compiled kernel %s in %.1f s", target, time.perf_counter() - t0)
        return target
    finally:
        lock.unlink(missing_ok=True)


def _take_lock(path: Path) -> Path | None:
    try:
        if time.time() - path.stat().st_mtime > STALE_LOCK_S:
            path.unlink(missing_ok=True)
    except FileNotFoundError:
        pass
    try:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return None
    return path


def _build_here(name: str, out_dir: str) -> None:
    """In the build subprocess: compile kernel.jump_batch_serial with numba.pycc into out_dir."""
    if module_name() != name:
        raise SystemExit(f"kernel sources changed while building {name}")
    from numba.pycc import CC, compiler

    from hopstudy.sim import kernel

    class KernelFlags(compiler.Flags):
        """pycc compiles an export with default options; these are jump_batch_serial's own."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.error_model = "numpy"
            self.release_gil = True

    compiler.Flags = KernelFlags
    cc = CC(name, source_module=kernel)
    cc.output_dir = out_dir
    cc.target_cpu = "host" if _cpu_stamp() else ""
    cc.export(EXPORTED, SIGNATURE)(kernel.jump_batch_serial.py_func)
    cc.compile()
    os.replace(Path(out_dir) / cc.output_file, Path(out_dir) / module_path(name).name)
