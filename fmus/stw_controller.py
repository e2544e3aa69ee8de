"""STWController: pythonfmu co-simulation slave of the super-twisting controller.

A thin adapter over ``iwip_fmu.model.controller`` (eqs. (13)-(15), (21)-(22), (26)-(28),
(8)-(10)); its variables are the table ``iwip_fmu.model.variables.CONTROLLER``. Sampling
semantics as in ``iwip_fmu.reference``:

* ``exit_initialization_mode`` takes the first sample of the current inputs to give ``tau0``;
* every ``do_step`` takes one sample of the current inputs at the end of the step, with the
  step actually taken as the sample interval (``controller_sample``: the STW integral
  advances over it, forward Euler); a step within 1e-6 relative of ``h`` is taken as
  exactly ``h``, so at the nominal step the numbers are those of a fixed sample time;
* in Initialization Mode the outputs are the provisional values of the current inputs:
  what the first sample would give (no state advanced).

``reading`` (Integer): 0 = torque (the STW output ``v`` [N.m] is added to ``beta``:
``tau = v + beta``), 1 = acceleration (``v`` is ``u = ddtheta2`` [rad/s2]:
``tau = alpha v + beta``). Default gains: ``PRESETS["paper-torque"]``.

``anti_windup`` (Boolean, default false): conditional integration of (27) from the input
``tau_m``, the torque the actuator delivered over the interval just ended (wire
``plant.tau_m`` to it: ``orchestration/SystemStructure_motor.ssd``; unwired it stays 0);
``iwip_fmu.model.controller.integral_held``, docs/actuator.md.
"""

import importlib

CORE = "iwip_fmu"  # rewritten by iwip_fmu.export.builder to the vendored core package

_slave = importlib.import_module(CORE + ".slave.base")
_params = importlib.import_module(CORE + ".model.params")
_controller = importlib.import_module(CORE + ".model.controller")
_vars = importlib.import_module(CORE + ".model.variables")
_state = importlib.import_module(CORE + ".model.state")
Call = _slave.Call


def _make_config(values):
    """The controller configuration of the parameter ``values`` (instance ``__dict__`` or saved)."""
    reading = values["reading"]
    if reading not in (0, 1):
        raise _params.ParameterError(
            f"parameter 'reading' must be 0 (torque) or 1 (acceleration), got {reading!r}"
        )
    p = _params.IWIPParams(**{n: values[n] for n in _vars.MODEL_NAMES})
    gains = _controller.STWGains(
        values["k1"], values["k2"], values["alpha1"], _controller.READINGS[reading]
    )
    return _controller.ControllerConfig(
        gains, p, bool(values["use_observer"]), values["tau_max"], bool(values["anti_windup"])
    ).validated()


class STWController(_slave.AdapterSlave):
    """Disturbance-observer-based super-twisting controller of the IWIP."""

    spec = _vars.CONTROLLER

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._cfg = None
        self._w = 0.0
        self._provisional = (None, None)
        self._params = self.spec.names("parameter")

    def provisional_outputs(self):
        key = tuple(getattr(self, n) for n in self._params + self.input_names)
        if self._provisional[0] != key:
            try:
                cfg = _make_config(self.__dict__)
                _, tau, sigma, th1d = _controller.controller_sample(
                    0.0,
                    0.0,
                    None,
                    (self.theta1, self.dtheta1, self.dtheta2),
                    (self.d1_hat, self.d2_hat),
                    cfg,
                )
                y = (tau, sigma, th1d)
            except _params.ParameterError:  # reported by exit_initialization_mode
                y = (0.0, 0.0, 0.0)
            self._provisional = (key, y)
        return self._provisional[1]

    def initialize(self):
        try:
            cfg = _make_config(self.__dict__)
            self.h = _params.check_step(self.h)
        except _params.ParameterError as e:
            return self.fail(f"{self.call_name(Call.EXIT_INIT)}: {e}")
        self._cfg = cfg
        self._w = 0.0
        return self._sample(self.start_time, None, Call.EXIT_INIT)

    def _sample(self, t, dt, call=Call.DO_STEP):
        a, b, c, d, e = self.theta1, self.dtheta1, self.dtheta2, self.d1_hat, self.d2_hat
        s = a + b + c + d + e
        if s - s != 0.0:  # NaN or inf among the inputs
            return self.bad_inputs(t, call)
        if self._cfg.anti_windup:  # the delivered torque over the interval just ended
            tm = self.tau_m
            if tm - tm != 0.0:
                return self.bad_inputs(t, call)
            w, tau, sigma, th1d = _controller.controller_sample(
                self._w, self.sigma, dt, (a, b, c), (d, e), self._cfg, self.tau, tm
            )
        else:
            w, tau, sigma, th1d = _controller.controller_sample(
                self._w, self.sigma, dt, (a, b, c), (d, e), self._cfg
            )
        s = tau + sigma + th1d
        if s - s != 0.0:
            return self.bad_outputs(t, (tau, sigma, th1d), call)
        self._w, self.tau, self.sigma, self.theta1d = w, tau, sigma, th1d
        return True

    def step(self, t, dt):
        return self._sample(t, dt)

    def model_state(self):
        return {"w": self._w}  # the STW integral of (27); sigma, tau are variables

    @classmethod
    def restore_model(cls, values, model):
        if model is None:
            return {"_cfg": None, "_w": 0.0}
        if not isinstance(model, dict) or set(model) != {"w"}:
            raise _state.StateError("controller state must have the one field w")
        return {"_cfg": _make_config(values), "_w": _state.number(model["w"], "w")}
