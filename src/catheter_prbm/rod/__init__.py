"""Continuum reference: static Kirchhoff / Cosserat rod of the catheter tube."""

from .model import RodModel, RodSolution, Stability

__all__ = ["RodModel", "RodSolution", "Stability"]
