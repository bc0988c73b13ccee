"""Small Taichi arrays that the host reads and writes at every stop, without a launch.

On the CPU an ndarray lives in host memory, so a NumPy array over the same bytes reads what
the last kernel wrote (about 2 us) where ``to_numpy`` launches a copy kernel (about 1 ms on a
loaded machine) and a returned vector is rebuilt element by element in Python (about 1.5 ms for
32 numbers). Elsewhere the view falls back to copies (docs/performance.md, "The run path").
"""

from __future__ import annotations

import ctypes

import numpy as np
import taichi as ti
from taichi.lang import impl

_CTYPES = {ti.f64: ctypes.c_double, ti.i64: ctypes.c_int64, ti.i32: ctypes.c_int32}


class HostView:
    """The scalars of a 1-D ndarray ``arr`` (f64, i64 or i32) as NumPy: :meth:`read` gives
    them as they are after the last launch, :meth:`write` sets them before the next one.
    Zero-copy on the CPU, ``to_numpy``/``from_numpy`` elsewhere.

    Args:
        arr: the ndarray; it must stay alive and the same object while the view is used.
    """

    def __init__(self, arr):
        self.arr = arr
        self.view = None
        self._prog = impl.get_runtime().prog
        if impl.current_cfg().arch == ti.cpu and arr.dtype in _CTYPES and len(arr.shape) == 1:
            ptr = self._prog.get_ndarray_data_ptr_as_int(arr.arr)
            buf = (_CTYPES[arr.dtype] * arr.shape[0]).from_address(ptr)
            self.view = np.ctypeslib.as_array(buf)

    def read(self) -> np.ndarray:
        """A copy of the values now (the kernels of this process are synchronised first)."""
        if self.view is None:
            return self.arr.to_numpy()
        self._prog.synchronize()
        return self.view.copy()

    def write(self, values: np.ndarray) -> None:
        """Set every value (as the array's type)."""
        if self.view is None:
            self.arr.from_numpy(np.asarray(values, dtype=self.arr.to_numpy().dtype))
            return
        self._prog.synchronize()
        self.view[:] = values


__all__ = ["HostView"]
