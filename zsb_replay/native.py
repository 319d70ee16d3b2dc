"""The compiled ZSB kernel loaded without numba: a cached object file run through llvmlite.

Importing numba and loading its on-disk cache costs about 0.26 s per process on the
2-core benchmark machine (0.13 s for ``import numba``, 0.13 s for the registries it
builds on the first call), a third of a one-hour replay. The kernel itself needs none of
that: :func:`zsb_replay.filter._compiled_zsb.build_native` compiles the same numba code
behind a plain C signature into a relocatable object file, once; later processes load it
with llvmlite alone (~0.03 s) and call it through ctypes.

The object file is cached beside numba's cache (``zsb_replay/filter/__pycache__``, else
``$NUMBA_CACHE_DIR/zsb-replay``, ``$XDG_CACHE_HOME/zsb-replay`` or ``~/.cache/zsb-replay``,
else a private folder in the temporary directory), keyed by the kernel's source, the
Python, llvmlite and numba versions, and the host CPU. Anything unexpected (no llvmlite,
not an ELF platform, a stale or damaged file, a symbol that cannot be resolved) means
"no native kernel": the numba dispatcher, and failing that the numpy form, run instead.
``ZSB_REPLAY_NATIVE=0`` turns this path off.

The object leaves a few symbols undefined: the C library's ``log``/``exp`` (found in the
process), Python C-API ones on numba's error path (resolved from the running Python), and
numba runtime helpers for exceptions and reference counts. The kernel never raises and
never allocates, so those helpers are never reached; they are bound to a trap that aborts
the process with a message rather than to nothing.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import logging
import os
import struct
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .filter.zsb import (
    EPOCH_COLUMNS,
    FixInputs,
    ZsbOutput,
    ZsbParams,
    check_fixes,
    finish_output,
    process_noise,
)

__all__ = ["ENV_VAR", "NativeKernel", "build_native_kernel", "load_native_kernel"]

logger = logging.getLogger(__name__)

#: ``ZSB_REPLAY_NATIVE=0`` disables the native path (numba's dispatcher runs instead).
ENV_VAR = "ZSB_REPLAY_NATIVE"

_SOURCE = Path(__file__).resolve().parent / "filter" / "_compiled_zsb.py"
_PREFIX = "zsb_native"

_c_double, _c_int64, _ptr = ctypes.c_double, ctypes.c_int64, ctypes.c_void_p
_ARGTYPES = (
    _ptr, _c_int64, _c_double, _c_double, _c_double, _c_double, _c_int64, _c_double, _c_double,
    _ptr, _ptr, _ptr, _ptr, _ptr, _c_int64, _ptr, _ptr, _ptr, _ptr, _c_int64, _ptr,
)  # fmt: skip

# Objects that must live as long as the loaded code: engines, trap callbacks.
_KEEP: list[Any] = []


def enabled() -> bool:
    """Whether the native path may be used (``ZSB_REPLAY_NATIVE`` is not 0/false/no/off)."""
    return os.environ.get(ENV_VAR, "").strip().lower() not in ("0", "false", "no", "off")


def _numba_version() -> str:
    """The installed numba's version, without importing it (its dist-info folder name)."""
    import importlib.util

    spec = importlib.util.find_spec("numba")
    if spec is None or not spec.origin:
        return "?"
    site = Path(spec.origin).resolve().parent.parent
    infos = sorted(site.glob("numba-*.dist-info"))
    return infos[-1].name if infos else "?"


def cache_key() -> str:
    """What the cached object depends on: source, versions, host CPU (hex digest)."""
    import llvmlite
    import llvmlite.binding as llvm

    digest = hashlib.sha256(_SOURCE.read_bytes())
    for part in (
        sys.version,
        llvmlite.__version__,
        _numba_version(),
        llvm.get_host_cpu_name(),
        llvm.get_host_cpu_features().flatten(),
    ):
        digest.update(b"\0" + str(part).encode())
    return digest.hexdigest()


def _folders() -> list[Path]:
    """Where the object file may be cached, in the order they are tried."""
    folders = [_SOURCE.parent / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        folders.append(Path(os.environ["NUMBA_CACHE_DIR"]) / "zsb-replay")
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    folders.append(Path(xdg) / "zsb-replay")
    from .kernel import private_temp_folder

    private = private_temp_folder()  # only if this user's and writable by nobody else
    if private is not None:
        folders.append(private)
    return folders


def _paths(folder: Path, key: str) -> tuple[Path, Path]:
    stem = f"{_PREFIX}-{key[:24]}"
    return folder / f"{stem}.o", folder / f"{stem}.json"


def _undefined_symbols(obj: bytes) -> set[str] | None:
    """Undefined symbols of an ELF64 little-endian object, or None if it is not one."""
    if obj[:4] != b"\x7fELF" or obj[4] != 2 or obj[5] != 1:
        return None
    shoff = struct.unpack_from("<Q", obj, 0x28)[0]
    shentsize, shnum = struct.unpack_from("<HH", obj, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", obj, shoff + i * shentsize) for i in range(shnum)]
    names: set[str] = set()
    for _name, sh_type, _f, _a, off, size, link, _i, _al, entsize in sections:
        if sh_type != 2:  # SHT_SYMTAB
            continue
        str_off = sections[link][4]
        for pos in range(off, off + size, entsize or 24):
            st_name, _info, _other, st_shndx = struct.unpack_from("<IBBH", obj, pos)
            if st_shndx == 0 and st_name:
                end = obj.index(b"\0", str_off + st_name)
                names.add(obj[str_off + st_name : end].decode())
    return names


def _trap(name: str) -> int:
    """Address of a function that aborts the process, naming ``name`` (never reached)."""

    def trap() -> None:  # pragma: no cover  (reaching it is the bug it reports)
        sys.stderr.write(f"zsb-replay: internal error: native kernel called {name}\n")
        sys.stderr.flush()
        os.abort()

    callback = ctypes.CFUNCTYPE(None)(trap)
    _KEEP.append(callback)
    return int(ctypes.cast(callback, ctypes.c_void_p).value or 0)


def _python_symbol(name: str) -> int | None:
    """Address of a symbol of the running Python (C-API functions and data)."""
    try:
        return ctypes.addressof(ctypes.c_char.in_dll(ctypes.pythonapi, name))
    except ValueError:
        return None


class NativeKernel:
    """The loaded native kernel: call it like :func:`~zsb_replay.filter.zsb.zsb_filter`.

    Attributes:
        path: The object file it was loaded from.
    """

    def __init__(self, func: Any, work_rows: int, vector_min: int, path: Path) -> None:
        self._func = func
        self._work_rows = work_rows
        self._vector_min = vector_min
        self.path = path

    def __call__(self, params: ZsbParams, fixes: FixInputs) -> ZsbOutput:
        """Run the ZSB recursion over every epoch (same contract as ``zsb_filter``).

        Raises:
            ValueError: Malformed measurements or a non-positive innovation variance.
        """
        n, m = len(fixes), params.m
        check_fixes(fixes)
        q_a, q_b = process_noise(params, fixes.dt_s, fixes.dl_m)
        ins = [_c_f64(x, n) for x in (fixes.z_baro_m, fixes.z_ref_m, fixes.r_ref_m2, q_a, q_b)]
        grid = _c_f64(params.a_grid, m)
        cols = np.empty((len(EPOCH_COLUMNS), n), dtype=np.float64)
        alpha = np.zeros((n, m), dtype=np.float64)  # the kernel writes only non-zero weights
        gated = np.zeros(n, dtype=np.uint8)
        n_eff = np.empty(n, dtype=np.float64)
        work = np.empty((self._work_rows, m), dtype=np.float64)
        status = self._func(
            grid.ctypes.data,
            m,
            float(params.h0_m),
            float(params.r_o_m2),
            float(params.a_init),
            0.0 if params.b_init_m is None else float(params.b_init_m),
            int(params.b_init_m is None),
            float(params.p_b_init_m2),
            float(params.nis_gate),
            *(x.ctypes.data for x in ins),
            n,
            cols.ctypes.data,
            alpha.ctypes.data,
            gated.ctypes.data,
            n_eff.ctypes.data,
            self._vector_min,
            work.ctypes.data,
        )
        if status >= 0:
            raise ValueError(
                "ZSB innovation variance is not positive (P_pred, R_o and R_ref are all 0 "
                f"or a measurement is not finite) at epoch {status}"
            )
        return finish_output(params, cols, alpha, gated.view(np.bool_), ins[3], ins[4], n_eff=n_eff)


def _c_f64(values: Any, n: int) -> np.ndarray[Any, np.dtype[np.float64]]:
    """A C-contiguous float64 array of exactly n values (the kernel reads n of them)."""
    arr = np.ascontiguousarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"native kernel: expected {n} values, got shape {arr.shape}")
    return arr


def _load(obj_path: Path, meta_path: Path, key: str) -> NativeKernel | None:
    """Load one cached object file; None (with a debug log) when it cannot be used."""
    import llvmlite.binding as llvm

    meta = json.loads(meta_path.read_text())
    if meta.get("key") != key:
        return None
    obj = obj_path.read_bytes()
    if hashlib.sha256(obj).hexdigest() != meta.get("sha256"):
        logger.debug("native kernel %s: damaged (checksum), ignored", obj_path)
        return None
    undefined = _undefined_symbols(obj)
    if undefined is None:
        logger.debug("native kernel: not an ELF object on this platform, not used")
        return None
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    for name in sorted(undefined):
        if llvm.address_of_symbol(name) is not None:
            continue
        address = _python_symbol(name)
        if address is None:
            if not name.startswith(("numba_", "NRT_")):
                logger.debug("native kernel: cannot resolve %s, not used", name)
                return None
            address = _trap(name)
        llvm.add_symbol(name, address)
    machine = llvm.Target.from_default_triple().create_target_machine(codemodel="jitdefault")
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), machine)
    engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    address = engine.get_function_address(str(meta["symbol"]))
    if not address:
        return None
    _KEEP.append(engine)
    func = ctypes.CFUNCTYPE(_c_int64, *_ARGTYPES)(address)
    return NativeKernel(func, int(meta["work_rows"]), int(meta["vector_min"]), obj_path)


def load_native_kernel() -> NativeKernel | None:
    """The native kernel from its on-disk cache, without importing numba; None if absent.

    Returns:
        The loaded kernel, or None (not built yet, stale, damaged, unsupported, disabled).
    """
    if not enabled():
        return None
    try:
        key = cache_key()
        for folder in _folders():
            obj_path, meta_path = _paths(folder, key)
            if obj_path.is_file() and meta_path.is_file():
                kernel = _load(obj_path, meta_path, key)
                if kernel is not None:
                    logger.debug("native kernel loaded from %s", obj_path)
                    return kernel
    except Exception as exc:  # llvmlite missing or broken, unreadable cache: not used
        logger.debug("native kernel not loaded: %s: %s", type(exc).__name__, exc)
    return None


def _save(key: str, obj: bytes, symbol: str, work_rows: int, vector_min: int) -> Path | None:
    """Write the object file and its description atomically into the first writable folder."""
    meta = {
        "key": key,
        "symbol": symbol,
        "sha256": hashlib.sha256(obj).hexdigest(),
        "work_rows": work_rows,
        "vector_min": vector_min,
    }
    for folder in _folders():
        try:
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            obj_path, meta_path = _paths(folder, key)
            for path, data in ((obj_path, obj), (meta_path, json.dumps(meta).encode())):
                fd, tmp = tempfile.mkstemp(dir=folder, prefix=path.name, suffix=".tmp")
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                os.replace(tmp, path)
        except OSError:
            continue
        return obj_path
    return None


def build_native_kernel() -> NativeKernel | None:
    """Compile the native kernel with numba, cache it on disk and load it.

    Imports numba (this run pays for it; the next ones load the cached file).

    Returns:
        The loaded kernel, or None when it cannot be built, saved or loaded.
    """
    if not enabled():
        return None
    try:
        from .filter import _compiled_zsb

        key = cache_key()
        obj, symbol, _ = _compiled_zsb.build_native()
        obj_path = _save(key, obj, symbol, _compiled_zsb.WORK_ROWS, _compiled_zsb._VECTOR_MIN)
        if obj_path is None:
            logger.debug("native kernel built but no cache folder is writable")
            return None
        logger.debug("native kernel compiled and cached in %s", obj_path)
        return _load(obj_path, _paths(obj_path.parent, key)[1], key)
    except Exception as exc:  # numba internals changed, no writable folder: not used
        logger.debug("native kernel not built: %s: %s", type(exc).__name__, exc)
        return None


def native_or_none() -> Callable[[ZsbParams, FixInputs], ZsbOutput] | None:
    """The cached native kernel, else a freshly built one, else None."""
    return load_native_kernel() or build_native_kernel()
