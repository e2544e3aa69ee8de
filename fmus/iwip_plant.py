"""IWIPPlant: pythonfmu co-simulation slave of the inertia wheel inverted pendulum.

A thin adapter over ``iwip_fmu.model.plant.Plant`` (eq. (12) with the disturbances of (29),
RK4 with ``substeps`` sub-steps per communication step). ``iwip-fmu build`` bundles the
core under a vendored name and rewrites the ``CORE = ...`` line below to it, so the FMU
runs the core it was built with (see ``iwip_fmu.build.fmus``).

Outputs depend on no input (direct feedthrough free): the measurement after a step only
depends on the inputs held over that step. In Initialization Mode they are the initial
measurement of the current parameters (``theta1_0``... through quantisation, delay and the
first noise draw of ``seed``: what ``Plant(...).measurement()`` gives after
``exit_initialization_mode``), so masters exchanging values there (ecos, libcosim) see the
initial state. ``h`` [s] is the communication step: ``do_step`` checks ``step_size``
against it (relative 1e-6) and advances by ``h``.
"""
import importlib

CORE = "iwip_fmu"  # rewritten by iwip_fmu.build.fmus to the vendored core package

_adapter = importlib.import_module(CORE + ".fmu.adapter")
_params = importlib.import_module(CORE + ".model.params")
_plant = importlib.import_module(CORE + ".model.plant")

_STATE_PARAMETERS = ("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0")


class IWIPPlant(_adapter.AdapterSlave):
    """Inertia wheel inverted pendulum plant (Table I, eqs. (12), (29))."""

    parameters = _adapter.MODEL_PARAMETERS + (
        ("theta1_0", "real", 0.0, "[rad] initial pendulum angle from the upright vertical"),
        ("dtheta1_0", "real", 0.0, "[rad/s] initial pendulum rate"),
        ("theta2_0", "real", 0.0, "[rad] initial wheel angle relative to the body"),
        ("dtheta2_0", "real", 0.0, "[rad/s] initial wheel rate relative to the body"),
        ("substeps", "integer", 1, "[-] RK4 sub-steps per communication step (>= 1)"),
        ("tau_max", "real", 0.0, "[N.m] motor torque saturation; 0 = none"),
        ("b_visc", "real", 0.0, "[N.m.s/rad] wheel viscous friction"),
        ("tau_coulomb", "real", 0.0, "[N.m] wheel Coulomb friction"),
        ("encoder_cpr", "integer", 0, "[1/rev] encoder counts per revolution for both angles; 0 = ideal"),
        ("noise_std", "real", 0.0, "[rad/s] standard deviation of the additive velocity noise; 0 = none"),
        ("seed", "integer", 0, "[-] seed of the velocity noise"),
        ("delay_steps", "integer", 0, "[-] measurement delay in communication steps; 0 = none"),
        ("h", "real", 1e-3, "[s] communication step; must equal the step size given to doStep"),
    )
    inputs = (
        ("tau", 0.0, "[N.m] motor torque on the wheel (commanded; saturated at tau_max), held over the step"),
        ("d1", 0.0, "[N.m] external disturbance torque on the pendulum body, held over the step"),
        ("d2", 0.0, "[N.m] external disturbance torque on the wheel, held over the step"),
    )
    outputs = (
        ("theta1", "[rad] measured pendulum angle from the upright vertical"),
        ("dtheta1", "[rad/s] measured pendulum rate"),
        ("theta2", "[rad] measured wheel angle relative to the body"),
        ("dtheta2", "[rad/s] measured wheel rate relative to the body"),
    )
    output_dependencies = {"theta1": (), "dtheta1": (), "theta2": (), "dtheta2": ()}
    initial_dependencies = {
        name: _STATE_PARAMETERS + ("encoder_cpr", "noise_std", "seed") for name in ("theta1", "dtheta1", "theta2", "dtheta2")
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "Inertia wheel inverted pendulum, eq. (12) with input disturbances (29), RK4"
        self._plant = None
        self._provisional = (None, None)
        self.install_provisional_getters()

    def _make_plant(self):
        p = _params.IWIPParams(*(getattr(self, name) for name in _params.PARAM_INFO))
        cfg = _plant.PlantConfig(
            params=p,
            substeps=self.substeps,
            tau_max=self.tau_max,
            b_visc=self.b_visc,
            tau_coulomb=self.tau_coulomb,
            encoder_cpr=self.encoder_cpr,
            noise_std=self.noise_std,
            seed=self.seed,
            delay_steps=self.delay_steps,
        )
        return _plant.Plant(cfg, tuple(getattr(self, name) for name in _STATE_PARAMETERS))

    def initialized(self):
        return self._plant is not None

    def provisional_outputs(self):
        key = tuple(getattr(self, name) for name, _, _, _ in self.parameters)
        if self._provisional[0] != key:
            try:
                y = self._make_plant().measurement()
            except _params.ParameterError:  # reported by exit_initialization_mode
                y = tuple(float(getattr(self, name)) for name in _STATE_PARAMETERS)
            self._provisional = (key, y)
        return self._provisional[1]

    def exit_initialization_mode(self):
        try:
            self.h = _params.check_positive("h", self.h)
            plant = self._make_plant()
        except _params.ParameterError as e:
            return self.fail(str(e))
        self._plant = plant
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = plant.measurement()

    def do_step(self, current_time, step_size):
        if not self.check_step(current_time, step_size):
            return False
        tau, d1, d2 = self.tau, self.d1, self.d2
        s = tau + d1 + d2
        if s - s != 0.0:  # NaN or inf among the inputs
            return self.bad_inputs(current_time)
        try:
            y = self._plant.step(tau, d1, d2, self.h)
        except _params.ParameterError as e:  # the core's bounds (|tau|, |d1|, |d2| <= 1000 N.m, h <= 1 s)
            return self.fail(f"fmi2DoStep at t={current_time!r} s: {e}")
        s = y[0] + y[1] + y[2] + y[3]
        if s - s != 0.0:
            return self.bad_outputs(current_time, y)
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = y
        return True
