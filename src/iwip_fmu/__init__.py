"""iwip-fmu: FMI co-simulation of the inertia wheel inverted pendulum under DO-based super-twisting control.

The package itself is FMI-free: parameters, plant, controller, observer and a monolithic
reference simulation. The FMUs in ``fmus/`` are thin adapters over it.
"""
__version__ = "0.1.0"
