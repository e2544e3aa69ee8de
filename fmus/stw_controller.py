"""STWController: pythonfmu co-simulation slave of the super-twisting controller.

A thin adapter over ``iwip_fmu.model.controller.STWController`` (eqs. (13)-(15), (21)-(22),
(26)-(28), (8)-(10)). Sampling semantics as in ``iwip_fmu.reference``:

* ``exit_initialization_mode`` processes the current inputs once with the sample time
  ``h`` (parameter; the master sets it to its communication step) to give ``tau0``;
* every ``do_step`` processes the current inputs once and writes ``tau``. The sample time
  is ``h``: a ``do_step`` whose ``step_size`` differs from ``h`` (relative 1e-6) fails,
  so the STW integral always advances exactly as in the reference;
* in Initialization Mode (before ``exit_initialization_mode``) the outputs are the
  provisional values of the current inputs: what the first processing would give, computed
  on a fresh controller (no state advanced; the real first processing still happens once,
  in ``exit_initialization_mode``).

``reading`` (Integer): 0 = torque (the STW output ``v`` [N.m] is added to ``beta``:
``tau = v + beta``), 1 = acceleration (``v`` is ``u = ddtheta2`` [rad/s2]:
``tau = alpha v + beta``). Default gains: ``PRESETS["paper-torque"]``.
"""
import importlib

CORE = "iwip_fmu"  # rewritten by iwip_fmu.build.fmus to the vendored core package

_adapter = importlib.import_module(CORE + ".fmu.adapter")
_params = importlib.import_module(CORE + ".model.params")
_controller = importlib.import_module(CORE + ".model.controller")

_PRESET = _controller.PRESETS["paper-torque"]
_INPUT_NAMES = ("theta1", "dtheta1", "dtheta2", "d1_hat", "d2_hat")


class STWController(_adapter.AdapterSlave):
    """Disturbance-observer-based super-twisting controller of the IWIP."""

    parameters = (
        ("k1", "real", _PRESET.k1, "[N.m/(rad/s)^0.5 (reading 0) or rad/s2/(rad/s)^0.5 (reading 1)] STW gain K1 of (26)"),
        ("k2", "real", _PRESET.k2, "[N.m/s (reading 0) or rad/s3 (reading 1)] STW integral gain K2 of (27)"),
        ("alpha1", "real", _PRESET.alpha1, "[1/s] weight of the angle error in the sliding variable (28)"),
        ("reading", "integer", _controller.READINGS.index(_PRESET.reading),
         "[-] gain reading: 0 = torque (tau = v + beta), 1 = acceleration (tau = alpha v + beta)"),
        ("use_observer", "boolean", False, "[-] use the disturbance estimates d1_hat, d2_hat (else taken as 0)"),
        ("tau_max", "real", 0.0, "[N.m] output torque limit; 0 = none"),
        ("h", "real", 1e-3, "[s] sample time; must equal the communication step size"),
    ) + _adapter.MODEL_PARAMETERS
    inputs = (
        ("theta1", 0.0, "[rad] measured pendulum angle"),
        ("dtheta1", 0.0, "[rad/s] measured pendulum rate"),
        ("dtheta2", 0.0, "[rad/s] measured wheel rate relative to the body"),
        ("d1_hat", 0.0, "[N.m] estimated disturbance torque on the pendulum body"),
        ("d2_hat", 0.0, "[N.m] estimated disturbance torque on the wheel"),
    )
    outputs = (
        ("tau", "[N.m] torque command for the wheel motor, held until the next sample"),
        ("sigma", "[rad/s] sliding variable (28) at the last sample"),
        ("theta1d", "[rad] desired pendulum angle (21) at the last sample"),
    )
    output_dependencies = {name: _INPUT_NAMES for name in ("tau", "sigma", "theta1d")}
    initial_dependencies = dict.fromkeys(("tau", "sigma", "theta1d"), _INPUT_NAMES + tuple(p[0] for p in parameters))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "Super-twisting controller on the strict-feedback form of the IWIP"
        self._ctrl = None
        self._provisional = (None, None)
        self.install_provisional_getters()

    def _make_controller(self):
        if self.reading not in (0, 1):
            raise _params.ParameterError(f"parameter 'reading' must be 0 (torque) or 1 (acceleration), got {self.reading!r}")
        p = _params.IWIPParams(*(getattr(self, name) for name in _params.PARAM_INFO))
        gains = _controller.STWGains(self.k1, self.k2, self.alpha1, _controller.READINGS[self.reading])
        cfg = _controller.ControllerConfig(gains, p, bool(self.use_observer), self.tau_max)
        return _controller.STWController(cfg)

    def initialized(self):
        return self._ctrl is not None

    def provisional_outputs(self):
        key = tuple(getattr(self, row[0]) for row in self.parameters) + tuple(getattr(self, n) for n in _INPUT_NAMES)
        if self._provisional[0] != key:
            try:
                ctrl = self._make_controller()
                tau = ctrl.step(*(getattr(self, n) for n in _INPUT_NAMES), _params.check_positive("h", self.h))
                y = (tau, ctrl.sigma, ctrl.theta1d)
            except _params.ParameterError:  # reported by exit_initialization_mode
                y = (0.0, 0.0, 0.0)
            self._provisional = (key, y)
        return self._provisional[1]

    def exit_initialization_mode(self):
        try:
            ctrl = self._make_controller()
            self.h = _params.check_positive("h", self.h)
        except _params.ParameterError as e:
            return self.fail(str(e))
        self._ctrl = ctrl
        self._sample(self.start_time)

    def _sample(self, t):
        a, b, c, d, e = self.theta1, self.dtheta1, self.dtheta2, self.d1_hat, self.d2_hat
        s = a + b + c + d + e
        if s - s != 0.0:  # NaN or inf among the inputs
            return self.bad_inputs(t)
        ctrl = self._ctrl
        tau = ctrl.step(a, b, c, d, e, self.h)
        s = tau + ctrl.sigma + ctrl.theta1d
        if s - s != 0.0:
            return self.bad_outputs(t, (tau, ctrl.sigma, ctrl.theta1d))
        self.tau, self.sigma, self.theta1d = tau, ctrl.sigma, ctrl.theta1d
        return True

    def do_step(self, current_time, step_size):
        return self.check_step(current_time, step_size) and self._sample(current_time)
