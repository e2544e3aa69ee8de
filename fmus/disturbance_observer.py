"""DisturbanceObserver: pythonfmu co-simulation slave of the disturbance observer (31).

A thin adapter over ``iwip_fmu.model.observer.DisturbanceObserver``: ``L1 = diag(phi, phi)``,
accelerations by differencing the measured velocities over the communication step,
``tau`` the torque applied over the last step (``tau_lag = 0``, Gauss-Seidel order
plant -> observer -> controller) or one sample newer (``tau_lag = 1``, Jacobi).

``exit_initialization_mode`` calls ``reset(dtheta1, dtheta2)`` with the current inputs
(``d_hat = 0``; the torque before the start time is 0, as in ``iwip_fmu.reference``: the
``tau`` input is not read there, so a master that exchanges provisional outputs in
Initialization Mode, e.g. ecos, libcosim or fmpy's container, initialises the observer as
the fmpy master does); every ``do_step`` calls ``step`` with the current inputs and the
parameter ``h`` [s] (``step_size`` is checked against it, relative 1e-6). ``d1_hat`` and
``d2_hat`` are 0 in Initialization Mode. The outputs are declared to depend on ``theta1``,
``dtheta1``, ``dtheta2`` but not on ``tau`` (it is the torque of the last step), which keeps
the loop's dependency graph acyclic.
"""
import importlib

CORE = "iwip_fmu"  # rewritten by iwip_fmu.build.fmus to the vendored core package

_adapter = importlib.import_module(CORE + ".fmu.adapter")
_params = importlib.import_module(CORE + ".model.params")
_observer = importlib.import_module(CORE + ".model.observer")


class DisturbanceObserver(_adapter.AdapterSlave):
    """Disturbance observer of the IWIP, eq. (31)."""

    parameters = (
        ("phi", "real", 5.0, "[1/s] observer gain, L1 = diag(phi, phi)"),
        ("tau_lag", "integer", 0, "[-] 0: tau is the torque over the last step; 1: it is one sample newer (Jacobi)"),
        ("h", "real", 1e-3, "[s] communication step; must equal the step size given to doStep"),
    ) + _adapter.MODEL_PARAMETERS
    inputs = (
        ("theta1", 0.0, "[rad] measured pendulum angle"),
        ("dtheta1", 0.0, "[rad/s] measured pendulum rate"),
        ("dtheta2", 0.0, "[rad/s] measured wheel rate relative to the body"),
        ("tau", 0.0, "[N.m] motor torque applied over the last step"),
    )
    outputs = (
        ("d1_hat", "[N.m] estimated disturbance torque on the pendulum body"),
        ("d2_hat", "[N.m] estimated disturbance torque on the wheel"),
    )
    output_dependencies = {name: ("theta1", "dtheta1", "dtheta2") for name in ("d1_hat", "d2_hat")}
    initial_dependencies = {"d1_hat": (), "d2_hat": ()}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = "Disturbance observer (31) of the IWIP"
        self._obs = None

    def exit_initialization_mode(self):
        try:
            self.h = _params.check_positive("h", self.h)
            p = _params.IWIPParams(*(getattr(self, name) for name in _params.PARAM_INFO))
            obs = _observer.DisturbanceObserver(_observer.ObserverConfig(self.phi, p, self.tau_lag))
        except _params.ParameterError as e:
            return self.fail(str(e))
        b, c = self.dtheta1, self.dtheta2
        s = self.theta1 + b + c + self.tau
        if s - s != 0.0:
            return self.bad_inputs(self.start_time)
        obs.reset(b, c)
        self._obs = obs
        self.d1_hat, self.d2_hat = obs.d1_hat, obs.d2_hat

    def do_step(self, current_time, step_size):
        if not self.check_step(current_time, step_size):
            return False
        a, b, c, d = self.theta1, self.dtheta1, self.dtheta2, self.tau
        s = a + b + c + d
        if s - s != 0.0:  # NaN or inf among the inputs
            return self.bad_inputs(current_time)
        d1, d2 = self._obs.step(a, b, c, d, self.h)
        s = d1 + d2
        if s - s != 0.0:
            return self.bad_outputs(current_time, (d1, d2))
        self.d1_hat, self.d2_hat = d1, d2
        return True
