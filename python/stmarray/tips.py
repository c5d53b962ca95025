"""Per-tip access to an :class:`~stmarray.Array`: ``array.tips[k]``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from . import _core
from ._args import _real

if TYPE_CHECKING:
    from .array import Array

class TipView:
    """Per-tip access: ``array.tips[k]``.

    Views of the same tip of the same array compare equal (and hash alike), so
    ``array.tips.index(view)`` and ``view in array.tips`` work; views of different arrays never
    compare equal.
    """

    def __init__(self, array: "Array", index: int) -> None:
        self._array = array
        self._k = index

    @property
    def index(self) -> int:
        return self._k

    def __eq__(self, other) -> bool:
        if not isinstance(other, TipView):
            return NotImplemented
        return self._array is other._array and self._k == other._k

    def __hash__(self) -> int:
        return hash((id(self._array), self._k))

    @property
    def mode(self) -> str:
        return self._array.engine.mode(self._k).name

    @property
    def status(self) -> str:
        """idle, tracking, saturated, tip_crash, pull_in, fault, approaching or channel_blinded.

        channel_blinded: the tip's shared preamp stayed clipped, and every engaged tip on it was
        withdrawn. A tip that touches clips the preamp at once, before any lock-in could show it,
        and a clipped channel carries no tone: which tip caused it cannot be told (the simulation
        knows: ``array.bank.contact_samples(k)``), so the one that touched is channel_blinded too.
        """
        return self._array.engine.status(self._k).name

    @property
    def last_event(self) -> str:
        return self._array.engine.last_event(self._k).name

    @property
    def setpoint_A(self) -> float:
        """Constant-current set-point (A)."""
        return self._array.engine.cc_setpoint_A(self._k)

    @setpoint_A.setter
    def setpoint_A(self, value: float) -> None:
        self._array.engine.set_cc_setpoint_A(self._k, _real("setpoint_A", value))

    @property
    def bias_V(self) -> float:
        """Sample bias at this tip (V). Refused below 1 mV in magnitude while the tip's loop reads
        the current (approaching, constant current, switching over, constant di/dz): the junction
        would carry none and the loop would drive the tip into the sample."""
        return self._array.bank.bias_V(self._k)

    @bias_V.setter
    def bias_V(self, value: float) -> None:
        self._array.engine.set_bias_V(self._k, _real("bias_V", value))

    @property
    def didz_setpoint_A(self) -> float:
        """di/dz set-point as raw lock-in amplitude (A)."""
        return self._array.engine.didz_setpoint_A(self._k)

    @didz_setpoint_A.setter
    def didz_setpoint_A(self, value: float) -> None:
        self._array.engine.set_didz_setpoint_A(self._k, _real("didz_setpoint_A", value))

    @property
    def gains(self):
        return self._array.engine.gains(self._k)

    @gains.setter
    def gains(self, value) -> None:
        if not isinstance(value, _core.LoopGains):
            raise TypeError(f"gains must be a LoopGains (tips[k].gains, changed, or tips[k].set_gains(...)), "
                            f"got {type(value).__name__} {value!r}")
        self._array.engine.set_gains(self._k, value)

    def set_gains(self, *, cc_ki_V_per_s: float | None = None, didz_ki_V_per_s: float | None = None,
                  omega_c_rad_s: float | None = None) -> None:
        g = self.gains
        if cc_ki_V_per_s is not None:
            g.cc_ki_V_per_s = _real("cc_ki_V_per_s", cc_ki_V_per_s)
        if didz_ki_V_per_s is not None:
            g.didz_ki_V_per_s = _real("didz_ki_V_per_s", didz_ki_V_per_s)
        if omega_c_rad_s is not None:
            g.omega_c_rad_s = _real("omega_c_rad_s", omega_c_rad_s)
        self.gains = g

    @property
    def frequency_hz(self) -> float:
        return self._array.engine.modulation_frequency_hz(self._k)

    @frequency_hz.setter
    def frequency_hz(self, value: float) -> None:
        """Retune by hand: the array's frequency plan no longer describes it, so
        ``array.rejection_db`` becomes None (plan again for a figure)."""
        f = _real("frequency_hz", value)
        before = self._array.engine.modulation_frequency_hz(self._k)
        self._array.engine.set_modulation(self._k, f)
        if f != before:
            self._array._plan_no_longer_holds()

    @property
    def modulation_V(self) -> float:
        return self._array.engine.modulation_amplitude_V(self._k)

    @property
    def modulation_nm(self) -> float:
        """Modulation amplitude at the tip (nm), from the bank's calibration. Setting it sets the
        voltage that moves the tip this far at its present tone (ValueError, naming the largest
        amplitude the tone reaches, past the DAC's 0.1 V headroom)."""
        return self._array.engine.tip_modulation_nm(self._k)

    @modulation_nm.setter
    def modulation_nm(self, amplitude_nm: float) -> None:
        before = self._array.engine.modulation_amplitude_V(self._k)
        self._array.engine.set_modulation_nm(self._k, _real("modulation_nm", amplitude_nm))
        if self._array.engine.modulation_amplitude_V(self._k) != before:
            self._array._plan_no_longer_holds()  # its bounds were for the old depth

    @property
    def channel(self) -> int:
        return self._array.bank.topology.channel_of_tip[self._k]

    def withdraw(self) -> None:
        """Retract to full retraction (on a shared channel through a soft ramp, so its mates see
        no current step)."""
        self._array.engine.withdraw(self._k)

    def hold(self) -> None:
        """Hold z where it is, out of any loop. The modulation stays as it is: a tip held from
        di/dz keeps its tone, so its lock-in (and its mates') keep reading."""
        self._array.engine.hold(self._k)

    def __repr__(self) -> str:
        return (f"Tip({self._k}: mode={self.mode}, status={self.status}, "
                f"f={self.frequency_hz:.1f} Hz, channel={self.channel})")


class _TipList(Sequence):
    """``array.tips``: a sequence of :class:`TipView`, indexed like a Python list (``tips[-1]`` is
    the last tip, slices give lists of views); indices must be integers."""

    def __init__(self, array: "Array") -> None:
        self._array = array

    def __len__(self) -> int:
        return self._array.n_tips

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [TipView(self._array, i) for i in range(*k.indices(len(self)))]
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"tip indices must be integers or slices, not {type(k).__name__} ({k!r})")
        n = len(self)
        i = int(k) + n if k < 0 else int(k)
        if not 0 <= i < n:
            raise IndexError(f"tip index {int(k)} out of range for an array of {n} tips "
                             f"(0..{n - 1}, or -{n}..-1 from the end)")
        return TipView(self._array, i)

    def __repr__(self) -> str:
        return f"<{len(self)} tips of {self._array!r}>"
