"""IWIPPlant: pythonfmu co-simulation slave of the inertia wheel inverted pendulum.

A thin adapter over ``iwip_fmu.model.plant.Plant`` (eq. (12) with the disturbances of (29));
its variables are the table ``iwip_fmu.model.variables.PLANT``. ``iwip-fmu build`` bundles
the core under a vendored name and rewrites the ``CORE = ...`` line below to it, so the FMU
runs the core it was built with (see ``iwip_fmu.export.builder``).

Any positive communication step: the held inputs are integrated over the step with RK4
sub-steps no longer than ``max_step`` (``iwip_fmu.model.plant.n_substeps``); a step within
1e-6 relative of ``h`` is taken as exactly ``h`` (``iwip_fmu.slave.fmi2``).

Outputs depend on no input (direct feedthrough free): the measurement after a step only
depends on the inputs held over that step. In Initialization Mode they are the initial
measurement of the current parameters (``theta1_0``... through quantisation, delay and the
first noise draw of ``seed``: what ``Plant(...).measurement()`` gives after
``exit_initialization_mode``), so masters exchanging values there (ecos, libcosim) see the
initial state.
"""

import importlib

CORE = "iwip_fmu"  # rewritten by iwip_fmu.export.builder to the vendored core package

_slave = importlib.import_module(CORE + ".slave.base")
_params = importlib.import_module(CORE + ".model.params")
_plant = importlib.import_module(CORE + ".model.plant")
_vars = importlib.import_module(CORE + ".model.variables")
Call = _slave.Call


def _make_plant(values):
    """The plant of the parameter ``values`` (a mapping: the instance's ``__dict__`` or a saved state)."""
    p = _params.IWIPParams(**{n: values[n] for n in _vars.MODEL_NAMES})
    cfg = _plant.PlantConfig(params=p, **{n: values[n] for n in _vars.PLANT_OPTIONS})
    return _plant.Plant(cfg, tuple(values[n] for n in _vars.X0_NAMES))


class IWIPPlant(_slave.AdapterSlave):
    """Inertia wheel inverted pendulum plant (Table I, eqs. (12), (29))."""

    spec = _vars.PLANT

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._plant = None
        self._provisional = (None, None)
        self._params = self.spec.names("parameter")

    def provisional_outputs(self):
        key = tuple(getattr(self, n) for n in self._params)
        if self._provisional[0] != key:
            try:
                plant = _make_plant(self.__dict__)
                y = plant.measurement() + plant.motor_output()
            except _params.ParameterError:  # reported by exit_initialization_mode
                y = tuple(float(getattr(self, n)) for n in _vars.X0_NAMES) + (0.0, 0.0)
            self._provisional = (key, y)
        return self._provisional[1]

    def initialize(self):
        try:
            self.h = _params.check_step(self.h)
            plant = _make_plant(self.__dict__)
        except _params.ParameterError as e:
            return self.fail(f"{self.call_name(Call.EXIT_INIT)}: {e}")
        self._plant = plant
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = plant.measurement()
        self.tau_m, self.i_m = plant.motor_output()
        return True

    def step(self, t, dt):
        tau, d1, d2 = self.tau, self.d1, self.d2
        s = tau + d1 + d2
        if s - s != 0.0:  # NaN or inf among the inputs
            return self.bad_inputs(t)
        try:
            y = self._plant.step(tau, d1, d2, dt)
        except (
            _params.ParameterError
        ) as e:  # the core's bounds (|tau|, |d1|, |d2| <= 1000 N.m, h <= 1 s)
            return self.fail(f"{self.call_name(Call.DO_STEP)} at t={t!r} s: {e}")
        s = y[0] + y[1] + y[2] + y[3]
        if s - s != 0.0:
            return self.bad_outputs(t, y)
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = y
        self.tau_m, self.i_m = self._plant.motor_output()
        return True

    def model_state(self):
        return self._plant.get_state()  # Plant.get_state: true state, noise, delay line, command

    @classmethod
    def restore_model(cls, values, model):
        if model is None:
            return {"_plant": None}
        plant = _make_plant(values)
        plant.set_state(model)
        return {"_plant": plant}
