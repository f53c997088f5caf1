"""The reference C LWPR (Klanke, Vijayakumar and Schaal, JMLR 9, 2008; github.com/ipab-slmc/lwpr), built from a
source checkout the user gives, outside this repository, and called from Python through ctypes.

``build(src)`` compiles the library's numeric sources (no XML, no threads) with ``shim.c`` (a flat interface:
the model on the heap, every setting an argument) into ``$XDG_CACHE_HOME/biped/lwpr-ref/<hash>/``, once per
version of the sources. ``ReferenceLWPR`` mirrors ``services.learning.lwpr.LWPR``'s ``update`` / ``predict``
for one sample, so `biped bench lwpr --reference SRC` times both the same way.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

SHIM = Path(__file__).with_name("lwpr_ref") / "shim.c"
SOURCES = ("lwpr.c", "lwpr_aux.c", "lwpr_math.c", "lwpr_mem.c")
CONFIG_H = "#define NUM_THREADS 1\n#define LIBRARY_API\n#define PACKAGE_STRING \"lwpr (reference)\"\n"
_dbl_p = ctypes.POINTER(ctypes.c_double)


class ReferenceError(RuntimeError):
    """The reference could not be found or built; the message says what and where."""


def build(src: Path) -> Path:
    """The shared library of the reference built from the checkout ``src`` (cached by content)."""
    src = Path(src)
    files = [src / "src" / name for name in SOURCES]
    missing = [str(p) for p in [*files, src / "include" / "lwpr.h"] if not p.is_file()]
    if missing:
        raise ReferenceError(f"{src}: not an LWPR source checkout (missing {', '.join(missing)})")
    compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if compiler is None:
        raise ReferenceError("no C compiler (cc or gcc) to build the reference LWPR")
    digest = hashlib.sha1()
    for p in [*files, *sorted((src / "include").glob("*.h")), SHIM]:
        digest.update(p.read_bytes())
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "biped" / "lwpr-ref" / digest.hexdigest()[:16]
    lib = cache / "liblwpr_ref.so"
    if lib.is_file():
        return lib
    cache.mkdir(parents=True, exist_ok=True)
    (cache / "lwpr_config.h").write_text(CONFIG_H)
    cmd = [compiler, "-O2", "-fPIC", "-shared", "-DHAVE_CONFIG_H", f"-I{cache}", f"-I{src / 'include'}",
           *map(str, files), str(SHIM), "-lm", "-o", str(lib)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise ReferenceError(f"building the reference LWPR failed: {r.stderr.strip().splitlines()[-1:]}")
    return lib


class ReferenceLWPR:
    """One C LWPR model: ``update(x, y)`` and ``predict(x)`` on float arrays (user units), like LWPR's."""

    def __init__(self, lib_path: Path, n_in: int, n_out: int = 1, *, init_D: float, init_alpha: float,
                 w_gen: float, w_prune: float = 1.0, penalty: float = 1e-6, diag_only: bool = True,
                 update_D: bool = True, meta: bool = False, norm_in=1.0, norm_out=1.0, w_cutoff: float = 0.001):
        lib = ctypes.CDLL(str(lib_path))
        lib.ref_new.restype = ctypes.c_void_p
        lib.ref_new.argtypes = [ctypes.c_int, ctypes.c_int, *[ctypes.c_double] * 5, *[ctypes.c_int] * 3,
                                _dbl_p, _dbl_p]
        lib.ref_update.argtypes = [ctypes.c_void_p, _dbl_p, _dbl_p, _dbl_p]
        lib.ref_predict.argtypes = [ctypes.c_void_p, _dbl_p, ctypes.c_double, _dbl_p]
        lib.ref_num_rfs.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.ref_free.argtypes = [ctypes.c_void_p]
        self._lib = lib
        self.n_in, self.n_out, self.cutoff = n_in, n_out, w_cutoff
        nin = np.broadcast_to(np.asarray(norm_in, float), (n_in,)).copy()
        nout = np.broadcast_to(np.asarray(norm_out, float), (n_out,)).copy()
        self._model = lib.ref_new(n_in, n_out, init_D, init_alpha, w_gen, w_prune, penalty, int(diag_only),
                                  int(update_D), int(meta), nin.ctypes.data_as(_dbl_p), nout.ctypes.data_as(_dbl_p))
        if not self._model:
            raise ReferenceError("the reference LWPR could not allocate a model")
        # the sample buffers, reused by every call (what a careful caller from Python does)
        self._x, self._y, self._out = np.zeros(n_in), np.zeros(n_out), np.zeros(n_out)
        self._px, self._py, self._pout = (a.ctypes.data_as(_dbl_p) for a in (self._x, self._y, self._out))

    def update(self, x, y) -> np.ndarray:
        self._x[:] = x
        self._y[:] = y
        if not self._lib.ref_update(self._model, self._px, self._py, self._pout):
            raise ReferenceError("the reference LWPR ran out of memory")
        return self._out.copy()

    def predict(self, x) -> np.ndarray:
        self._x[:] = x
        self._lib.ref_predict(self._model, self._px, self.cutoff, self._pout)
        return self._out.copy()

    def predict_many(self, X) -> np.ndarray:
        return np.array([self.predict(x) for x in X])

    @property
    def n_rfs(self) -> list[int]:
        return [self._lib.ref_num_rfs(self._model, i) for i in range(self.n_out)]

    def __del__(self) -> None:
        if getattr(self, "_model", None):
            self._lib.ref_free(self._model)
            self._model = None
