"""cg — coarse-grained continuum fields from DEM particles and contacts.

Conventions (SI units): stress is tension-positive, σ = −Σ_c f_c ⊗ l_c ψ_c with
f_c the force on particle a from b and l_c = X_a − X_b; pressure P = −tr σ / 3;
strain ε = sym ∇u is positive in extension.
"""
from .frame import Frame, FrameError
from .grid import Grid
from .kernel import Gaussian, Heaviside, Lucy
from .fields import coarse_grain
from . import io

__all__ = ["Frame", "FrameError", "Grid", "Gaussian", "Lucy", "Heaviside", "coarse_grain", "io"]
