"""Types of estimator._c_filters (estimator/_c/filters.c): the sections, the damper map, the IRI recursions."""

from typing import Any, TypeAlias

import numpy as np
from typing_extensions import Buffer

# PyArg_ParseTuple's "y*" (read) and "w*" (written): any C-contiguous buffer. ndarray is named as well:
# numpy's stubs give it __buffer__ only from Python 3.12 on. Sizes are "n" (int), flags "p" (bool).
_In: TypeAlias = Buffer | np.ndarray[Any, Any]
_Out: TypeAlias = Buffer | np.ndarray[Any, Any]

def cascade8(x: _In, sos: _In, zi: _Out, out: _Out, n: int, ns: int, accumulate: bool, unit: bool, /) -> None:
    """out[:n] = sosfilt(sos, x[:n], zi) (or out += ...) for ns <= 8 sections, zi updated; float64."""

def pair8(xa: _In, sa: _In, za: _Out, ua: bool, xb: _In, sb: _In, zb: _Out, ub: bool, out: _Out, accumulate: bool,
          so: _In, zo: _Out, uo: bool, lowpass: bool, n: int, na: int, nb: int, no: int, /) -> None:
    """Two section paths summed into out[:n] in one loop, then (lowpass) through so; delays updated."""

def damper_force(v: _In, c: _In, vg: _In, cg: _In, table: _In, slopes: _In, scale: float, uniform: bool, out: _Out,
                 n: int, ni: int, nj: int, /) -> None:
    """out[:n] = the damper map's bilinear, clamped force at velocities v and currents c; float64."""

def modal_chunk(u: _In, lam: _In, g: _In, w: _In, state: _Out, out: _Out, n: int, nm: int, /) -> None:
    """out[:n] += 2 Re(w_j m_j) over nm modes from state (complex128), state updated to the last m_j."""

def modal_rs(u: _In, lam: _In, g: _In, w: _In, state: _In, rs: _Out, nr: int, ns: int, nm: int, /) -> None:
    """rs (nr x ns) = |sum over the nm modes of 2 Re(w_j m_j)| per row, each row from its state."""
