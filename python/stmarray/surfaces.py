"""Surfaces the simulated tips image."""

from __future__ import annotations

from . import _core


class Surface:
    """Factories for simulated surfaces (all return C++ surface objects)."""

    @staticmethod
    def corrugated(
        *,
        period_x_nm: float = 0.384,
        period_y_nm: float = 0.768,
        amplitude_x_nm: float = 0.02,
        amplitude_y_nm: float = 0.03,
        barrier_eV: float = 2.0,
        conductance_S: float = 77.5e-6,
        barrier_rel: float = 0.0,
        conductance_rel: float = 0.0,
        step_x_nm: float | None = None,
        step_nm: float = 0.0,
    ):
        """A flat surface with sinusoidal corrugation (and an optional straight step)."""
        p = _core.CorrugatedSurfaceParams()
        p.period_x_nm = period_x_nm
        p.period_y_nm = period_y_nm
        p.amplitude_x_nm = amplitude_x_nm
        p.amplitude_y_nm = amplitude_y_nm
        p.barrier_eV = barrier_eV
        p.conductance_S = conductance_S
        p.barrier_rel = barrier_rel
        p.conductance_rel = conductance_rel
        if step_x_nm is not None:
            p.step_x_nm = step_x_nm
        p.step_nm = step_nm
        return _core.CorrugatedSurface(p)
