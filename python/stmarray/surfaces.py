"""Surfaces the simulated tips image."""

from __future__ import annotations

import math

from . import _core
from ._args import _UINT64_MAX, _int, _number_or_pair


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

    @staticmethod
    def si100_h(
        *,
        size_nm: float | tuple[float, float] = (120.0, 120.0),
        seed: int = 1,
        steps: str | bool | None = "vicinal",
        terrace_width_nm: float = 40.0,
        step_x_nm: float = 0.0,
        db_fraction: float = 0.002,
        defect_density_per_nm2: float = 0.004,
        barrier_eV: float = 2.0,
        conductance_S: float = 77.5e-6,
        barrier_rel_rms: float = 0.02,
        conductance_rel_rms: float = 0.02,
        phi_sigma_correlation: float = -1.0,
        **params,
    ):
        """Procedural Si(100)-2x1:H: dimer rows (0.384 nm x 0.768 nm), H sites, dangling bonds,
        defects, single-layer steps (0.136 nm) and anti-correlated barrier / conductance fields.

        The surface is infinite and evaluated where the tips are; ``size_nm`` (a number or
        (x, y)) only records where the chip is meant to work (``surface.size_nm``).
        steps: "vicinal" (seeded staircase of ``terrace_width_nm`` terraces; True), "single" (one
        straight step at ``step_x_nm``) or "none" (None / False). Any other field of
        ``Si100SurfaceParams`` can be given by name (e.g. ``row_corrugation_nm=0.03``).
        """
        size = _number_or_pair("size_nm", size_nm)
        if not all(v > 0 and math.isfinite(v) for v in size):
            raise ValueError(f"size_nm must be a positive number or (x, y) pair, got {size_nm!r}")
        p = _core.Si100SurfaceParams()
        p.seed = _int("seed", seed, lo=0, hi=_UINT64_MAX)  # 1.5 had given seed 1's surface
        kinds = {"vicinal": _core.Si100Steps.vicinal, True: _core.Si100Steps.vicinal,
                 "single": _core.Si100Steps.single_straight, "none": _core.Si100Steps.none,
                 None: _core.Si100Steps.none, False: _core.Si100Steps.none}
        if steps not in kinds:
            raise ValueError(f"steps must be 'vicinal', 'single' or 'none', got {steps!r}")
        p.steps = kinds[steps]
        p.terrace_width_nm = float(terrace_width_nm)
        p.single_step_x_nm = float(step_x_nm)
        p.natural_db_fraction = float(db_fraction)
        p.defect_density_per_nm2 = float(defect_density_per_nm2)
        p.barrier_eV = float(barrier_eV)
        p.conductance_S = float(conductance_S)
        p.barrier_rel_rms = float(barrier_rel_rms)
        p.conductance_rel_rms = float(conductance_rel_rms)
        p.phi_sigma_correlation = float(phi_sigma_correlation)
        for name, value in params.items():
            if name.startswith("_") or not hasattr(p, name):
                valid = sorted(n for n in dir(p) if not n.startswith("_"))
                raise TypeError(f"si100_h() got an unknown parameter {name!r}; valid: {', '.join(valid)}")
            setattr(p, name, value)
        surface = _core.Si100Surface(p)  # validates, with the C++ message on error
        surface.size_nm = size
        return surface
