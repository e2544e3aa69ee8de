"""Print the bound C on |da/dt| of the sliding dynamics behind the ``levant-acceleration`` preset.

Runs the reference loop with that preset from initial tilts and prints, per tilt, the
largest |da/dt| met (``iwip_fmu.reference.drift_rate_bound``) against ``b k2``; Levant's
condition asks ``b k2 > C``. Usage: ``python benchmarks/levant_bound.py``.
"""

from iwip_fmu.model.controller import LEVANT_C, PRESETS, ControllerConfig
from iwip_fmu.model.params import DEFAULT as P
from iwip_fmu.reference import LoopConfig, drift_rate_bound, simulate

g = PRESETS["levant-acceleration"]
b = P.i2 / (P.I + P.i2)
print(
    f"preset k1 = {g.k1:.1f}, k2 = {g.k2:.1f}, alpha1 = {g.alpha1}; design C = {LEVANT_C}, b k2 = {b * g.k2:.2f}"
)
for tilt in (0.02, 0.05, 0.08, 0.1, 0.15):
    r = simulate(
        LoopConfig(controller=ControllerConfig(gains=g), x0=(tilt, 0, 0, 0), stop_time=10.0)
    )
    ok = abs(r["theta1"][-1]) < 1e-3
    C = drift_rate_bound(r["theta1"], r["dtheta1"], r["dtheta2"], r["tau"], g, P)
    print(
        f"tilt {tilt:5.2f} rad: max |da/dt| = {C:8.2f} rad/s3, recovered: {ok}, condition b k2 > C: {b * g.k2 > C}"
    )
