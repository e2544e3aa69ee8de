"""DisturbanceObserver: pythonfmu co-simulation slave of the disturbance observer (31).

A thin adapter over ``iwip_fmu.model.observer`` (``L1 = diag(phi, phi)``); its variables are
the table ``iwip_fmu.model.variables.OBSERVER``. Every ``do_step`` takes one sample at the
end of the step with the step actually taken as the interval (``observer_update``):
accelerations by differencing the measured velocities over it, the exact filter factor
``1 - exp(-phi dt)``; a step within 1e-6 relative of ``h`` is taken as exactly ``h``.
``tau`` is the torque applied over the last step (``tau_lag = 0``, Gauss-Seidel order
plant -> observer -> controller) or one sample newer (``tau_lag = 1``, Jacobi).

``exit_initialization_mode`` starts from ``d_hat = 0`` with the current velocities as the
previous sample (the torque before the start time is 0, as in ``iwip_fmu.reference``: the
``tau`` input is not read there, so a master that exchanges provisional outputs in
Initialization Mode, e.g. ecos, libcosim or fmpy's container, initialises the observer as
the fmpy master does). ``d1_hat`` and ``d2_hat`` are 0 in Initialization Mode. The outputs
are declared to depend on ``theta1``, ``dtheta1``, ``dtheta2`` but not on ``tau`` (it is the
torque of the last step), which keeps the loop's dependency graph acyclic.
"""

import importlib

CORE = "iwip_fmu"  # rewritten by iwip_fmu.export.builder to the vendored core package

_slave = importlib.import_module(CORE + ".slave.base")
_params = importlib.import_module(CORE + ".model.params")
_observer = importlib.import_module(CORE + ".model.observer")
_vars = importlib.import_module(CORE + ".model.variables")
_state = importlib.import_module(CORE + ".model.state")
Call = _slave.Call


def _make_config(values):
    """The observer configuration of the parameter ``values`` (instance ``__dict__`` or saved)."""
    p = _params.IWIPParams(**{n: values[n] for n in _vars.MODEL_NAMES})
    return _observer.ObserverConfig(values["phi"], p, values["tau_lag"]).validated()


class DisturbanceObserver(_slave.AdapterSlave):
    """Disturbance observer of the IWIP, eq. (31)."""

    spec = _vars.OBSERVER

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._cfg = None
        self._state = None

    def initialize(self):
        try:
            self.h = _params.check_step(self.h)
            cfg = _make_config(self.__dict__)
        except _params.ParameterError as e:
            return self.fail(f"{self.call_name(Call.EXIT_INIT)}: {e}")
        b, c = self.dtheta1, self.dtheta2
        s = self.theta1 + b + c + self.tau
        if s - s != 0.0:
            return self.bad_inputs(self.start_time, Call.EXIT_INIT)
        self._cfg = cfg
        self._state = (0.0, 0.0, b, c, 0.0)  # DisturbanceObserver.reset(dtheta1, dtheta2)
        self.d1_hat = self.d2_hat = 0.0
        return True

    def step(self, t, dt):
        a, b, c, d = self.theta1, self.dtheta1, self.dtheta2, self.tau
        s = a + b + c + d
        if s - s != 0.0:  # NaN or inf among the inputs
            return self.bad_inputs(t)
        state, (d1, d2) = _observer.observer_update(self._state, (a, b, c), d, self._cfg, dt)
        s = d1 + d2
        if s - s != 0.0:
            return self.bad_outputs(t, (d1, d2))
        self._state = state
        self.d1_hat, self.d2_hat = d1, d2
        return True

    def model_state(self):
        return {"state": list(self._state)}  # observer_update's (31) filter state

    @classmethod
    def restore_model(cls, values, model):
        if model is None:
            return {"_cfg": None, "_state": None}
        if not isinstance(model, dict) or set(model) != {"state"}:
            raise _state.StateError("observer state must have the one field state")
        return {"_cfg": _make_config(values), "_state": _state.floats(model["state"], "state", 5)}
