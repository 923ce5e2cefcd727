"""Compile a generated module with the system C compiler and drive it through ctypes."""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from sim_core.codegen.cmodule import DIAG_FIELDS, CModule
from sim_core.codegen.translate import CodegenError

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")


def compiler() -> str:
    """The system C compiler (``$CC`` or ``cc``); raises :class:`CodegenError` if there is none."""
    cc = os.environ.get("CC", "cc")
    path = shutil.which(cc)
    if path is None:
        raise CodegenError(f"no C compiler: {cc!r} is not on PATH (Debian: apt-get install gcc)")
    return path


def write_sources(module: CModule, folder: Path) -> Path:
    """Write ``iwip_controller.h``/``.c`` into ``folder``; returns the .c path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "iwip_controller.h").write_text(module.header)
    src = folder / "iwip_controller.c"
    src.write_text(module.source)
    return src


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CodegenError(f"{' '.join(cmd)} failed:\n{proc.stderr.strip()}")


def compile_shared(module: CModule, folder: Path) -> Path:
    """Compile the module with ``cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic`` into a shared
    library in ``folder`` (plus ``iwip_controller.o``); returns the library's path."""
    src = write_sources(module, folder)
    cc = compiler()
    _run([cc, *CFLAGS, "-c", str(src), "-o", str(folder / "iwip_controller.o")])
    lib = folder / "libiwip_controller.so"
    _run([cc, *CFLAGS, "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"])
    return lib


def object_code_bytes(obj: Path) -> int:
    """Bytes of code and data (text + data + bss) in an object file, by ``size`` (file size if absent)."""
    tool = shutil.which("size")
    if tool is None:
        return obj.stat().st_size
    proc = subprocess.run([tool, str(obj)], capture_output=True, text=True, check=True)
    return int(proc.stdout.splitlines()[1].split()[3])


def cache_dir() -> Path:
    """Where compiled modules for software in the loop are kept (next to numba's cache)."""
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "iwip-lab" / "cexport"
    return root


def compile_cached(module: CModule) -> Path:
    """The shared library of ``module``, compiled once per distinct source text."""
    digest = hashlib.sha256((module.header + module.source + " ".join(CFLAGS)).encode()).hexdigest()[:20]
    folder = cache_dir() / digest
    lib = folder / "libiwip_controller.so"
    if not lib.exists():
        tmp = folder.with_name(f"{digest}.tmp{os.getpid()}")
        compile_shared(module, tmp)
        try:
            tmp.rename(folder)
        except OSError:  # another process won the race: use its build
            shutil.rmtree(tmp, ignore_errors=True)
    return lib


class CController:
    """A loaded module: ``init``, ``reset``, ``step`` and direct access to its struct."""

    def __init__(self, module: CModule, lib_path: Path) -> None:
        self.module = module
        real = ctypes.c_float if module.real == "float" else ctypes.c_double
        self._real = real
        self.np_real = np.float32 if module.real == "float" else np.float64
        names = [f.name for f in module.gains]
        state = [f.name for f in module.state] or ["unused"]
        fields = [*(f"g_{n}" for n in names), *(f"s_{n}" for n in state), *(f"d_{n}" for n in DIAG_FIELDS)]
        fields += ["output", "saturated"]
        self.fields = fields

        class Struct(ctypes.Structure):
            _fields_ = [(n, real) for n in fields]

        self.lib = ctypes.CDLL(str(lib_path))
        self.struct = Struct()
        self._ptr = ctypes.byref(self.struct)
        self.lib.iwip_controller_step.restype = real
        self.lib.iwip_controller_step.argtypes = [ctypes.POINTER(Struct), ctypes.POINTER(real)]
        self.lib.iwip_controller_size.restype = ctypes.c_ulong
        self.lib.iwip_controller_state_size.restype = ctypes.c_ulong
        if self.lib.iwip_controller_size() != ctypes.sizeof(Struct):
            raise CodegenError("the compiled iwip_controller's size differs from the generated layout")
        self._meas = (real * 4)()
        # A numpy view of the struct's members, in ``fields`` order (no copy).
        self.values = np.ctypeslib.as_array((real * len(fields)).from_buffer(self.struct))
        self.init()

    def init(self) -> None:
        """``iwip_controller_init``: exported gains, state at t = 0."""
        self.lib.iwip_controller_init(self._ptr)

    def reset(self) -> None:
        """``iwip_controller_reset``: state at t = 0, gains kept."""
        self.lib.iwip_controller_reset(self._ptr)

    def step(self, meas: np.ndarray) -> float:
        """One control step on measurement (theta1, theta1_dot, theta2, theta2_dot); the command."""
        buf = self._meas
        buf[0], buf[1], buf[2], buf[3] = float(meas[0]), float(meas[1]), float(meas[2]), float(meas[3])
        return float(self.lib.iwip_controller_step(self._ptr, buf))

    def set_gain(self, name: str, value: float) -> None:
        """Call the setter ``iwip_controller_set_<name>``."""
        fn = getattr(self.lib, f"iwip_controller_set_{name}")
        fn.argtypes = [ctypes.c_void_p, self._real]
        fn(ctypes.addressof(self.struct), value)

    def get(self, field: str) -> float:
        """A member of the struct (``g_<gain>``, ``s_<state>``, ``d_<diag>``, ``output``, ``saturated``)."""
        return float(getattr(self.struct, field))

    def set_state(self, name: str, value: float) -> None:
        """Write internal state ``name`` (a harness's way to start from a given state)."""
        setattr(self.struct, f"s_{name}", value)

    def replay(self, meas: np.ndarray) -> np.ndarray:
        """Commands for every row of ``meas`` (n x 4), from the state after :meth:`init`."""
        self.init()
        out = np.empty(meas.shape[0])
        for i in range(meas.shape[0]):
            out[i] = self.step(meas[i])
        return out


def load(module: CModule, folder: Path | None = None) -> CController:
    """Compile (into ``folder``, or the cache) and load ``module``."""
    lib = compile_shared(module, folder) if folder is not None else compile_cached(module)
    return CController(module, lib)
