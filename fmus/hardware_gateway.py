"""HardwareGateway: the IWIPPlant interface, served by a bench over IWGP/2 (docs/gateway-protocol.md).

Same inputs (``tau``, ``d1``, ``d2`` [N.m]), outputs (``theta1``, ``dtheta1``, ``theta2``,
``dtheta2``) and plant parameters as ``IWIPPlant``, so swapping plant and gateway is one line
in the SSP file. The plant parameters are sent to the bench in the HELLO (``send_config``):
the virtual bench (``iwip-fmu bench``) applies them, a real bench ignores them (its physics
are what they are) and says so in the HELLO_ACK, which is logged. ``d1``/``d2`` are sent
with every command; the virtual bench applies them as simulated pushes, a real bench
ignores them.

Gateway parameters: ``host`` (String, 127.0.0.1), ``port``, ``key_file`` (String; the key is
read at initialisation, kept in memory only, never written into the FMU, results or log),
``mode`` (0 lockstep, 1 real time), ``step_timeout`` [s], ``retries``, ``stale_after`` [s].
Extra outputs: ``status`` (bit field, see ``protocol.Status``) and ``data_age`` [s] (real time).

The handshake happens in ``fmi2ExitInitializationMode``; a wrong key, an unreachable bench,
a refused configuration or a lost reply after the bounded retries fail the FMI call with
a logged ``fmi2Error`` message naming the cause; the call returns ``fmi2Error`` (see
``iwip_fmu.fmu.adapter``).
"""
import importlib
import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, String

CORE = "iwip_fmu"  # rewritten by iwip_fmu.build.fmus to the vendored core package

_adapter = importlib.import_module(CORE + ".fmu.adapter")
P = importlib.import_module(CORE + ".gateway.protocol")
_client = importlib.import_module(CORE + ".gateway.client")
GatewayClient, GatewayError = _client.GatewayClient, _client.GatewayError

_PLANT = (
    ("theta1_0", "real", 0.0, "[rad] initial pendulum angle (sent to the bench)"),
    ("dtheta1_0", "real", 0.0, "[rad/s] initial pendulum rate (sent to the bench)"),
    ("theta2_0", "real", 0.0, "[rad] initial wheel angle (sent to the bench)"),
    ("dtheta2_0", "real", 0.0, "[rad/s] initial wheel rate (sent to the bench)"),
    ("substeps", "integer", 1, "[-] RK4 sub-steps per communication step (sent to the bench)"),
    ("tau_max", "real", 0.0, "[N.m] motor torque saturation, 0 = none (sent to the bench)"),
    ("b_visc", "real", 0.0, "[N.m.s/rad] wheel viscous friction (sent to the bench)"),
    ("tau_coulomb", "real", 0.0, "[N.m] wheel Coulomb friction (sent to the bench)"),
    ("encoder_cpr", "integer", 0, "[-] encoder counts per revolution, 0 = ideal (sent to the bench)"),
    ("noise_std", "real", 0.0, "[rad/s] velocity noise standard deviation (sent to the bench)"),
    ("seed", "integer", 0, "[-] seed of the velocity noise (sent to the bench)"),
    ("delay_steps", "integer", 0, "[-] measurement delay in steps (sent to the bench)"),
)
_GATEWAY = (
    ("port", "integer", 47800, "[-] UDP port of the bench"),
    ("mode", "integer", 0, "[-] 0 lockstep (bench steps once per command), 1 real time (bench clock)"),
    ("step_timeout", "real", 1.0, "[s] lockstep: budget of one step incl. retries; real time: link-loss timeout"),
    ("retries", "integer", 5, "[-] lockstep: resends of a command (same sequence number) within step_timeout"),
    ("stale_after", "real", 0.002, "[s] real time: longest wait for a reply; older data is flagged stale"),
    ("send_config", "boolean", True, "[-] send the plant parameters to the bench in HELLO"),
)
_CONFIG_NAMES = tuple(P.CONFIG_F64 + P.CONFIG_U32)


class HardwareGateway(_adapter.AdapterSlave):
    """Gateway to a test bench (real or ``iwip-fmu bench``) with the IWIPPlant interface."""

    parameters = _adapter.MODEL_PARAMETERS + _PLANT + _GATEWAY
    inputs = (
        ("tau", 0.0, "[N.m] motor torque command, sent to the bench"),
        ("d1", 0.0, "[N.m] external torque on the body (applied by the virtual bench, ignored by a real one)"),
        ("d2", 0.0, "[N.m] external torque on the wheel (applied by the virtual bench, ignored by a real one)"),
    )
    outputs = (
        ("theta1", "[rad] pendulum angle from the upright vertical, measured by the bench"),
        ("dtheta1", "[rad/s] pendulum angular rate, measured by the bench"),
        ("theta2", "[rad] wheel angle relative to the body, measured by the bench"),
        ("dtheta2", "[rad/s] wheel angular rate relative to the body, measured by the bench"),
        ("data_age", "[s] real time: age of the measurement (0 in lockstep)"),
    )
    output_dependencies = {"theta1": (), "dtheta1": (), "theta2": (), "dtheta2": (), "data_age": (), "status": ()}
    initial_dependencies = {**{name: ("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0", "encoder_cpr", "noise_std", "seed")
                               for name in ("theta1", "dtheta1", "theta2", "dtheta2")}, "data_age": (), "status": ()}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.description = ("Hardware gateway with the IWIPPlant interface: each step sends tau (d1, d2) to a "
                            "test bench over IWGP/2 (UDP, HMAC-SHA256) and returns its measurements")
        self.host = "127.0.0.1"
        self.key_file = ""
        self.status = 0
        for name, text in (("host", "bench address (default 127.0.0.1)"),
                           ("key_file", "path of the shared key file (read at initialisation, never stored)")):
            self.register_variable(String(name, causality=Fmi2Causality.parameter,
                                          variability=Fmi2Variability.fixed, description=text))
        self.register_variable(Integer("status", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       initial=Fmi2Initial.calculated,
                                       description="[-] status bits: 1 watchdog, 2 torque clamped, 4 fault, "
                                                   "8 stale, 16 stopped"))
        self._client: GatewayClient | None = None
        self._initial_outputs()

    def _initial_outputs(self) -> None:
        self.theta1, self.dtheta1 = float(self.theta1_0), float(self.dtheta1_0)
        self.theta2, self.dtheta2 = float(self.theta2_0), float(self.dtheta2_0)
        self.data_age = 0.0

    def enter_initialization_mode(self):
        self._initial_outputs()

    def exit_initialization_mode(self):
        self._close()  # a re-initialised instance opens a new session (one GatewayClient per session)
        if not self.key_file:
            return self.fail("parameter 'key_file' is empty: set it to the path of the key file shared with the bench")
        try:
            key = P.load_key(self.key_file)
        except P.KeyFileError as e:
            return self.fail(str(e))
        config = {k: getattr(self, k) for k in _CONFIG_NAMES} if self.send_config else None
        try:
            client = GatewayClient(self.host, self.port, key, mode=self.mode, step_timeout=self.step_timeout,
                                   retries=self.retries, config=config, stale_after=self.stale_after,
                                   key_label=f"key_file '{self.key_file}'")
            del key
            ack = client.connect()
        except GatewayError as e:
            return self.fail(f"handshake failed: {e}")
        self._client = client
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = ack.y0
        self.status = 0
        if config is not None and not ack.config_applied:
            self.log(f"{self.instance_name}: the bench ignored the plant parameters (a real bench keeps its physics)")
        self.log(f"{self.instance_name}: session {client.session:08x} with bench {client.where}, "
                 f"mode {P.Mode(self.mode).name.lower()}, tau limit {ack.tau_limit:g} N.m, "
                 f"watchdog {ack.watchdog * 1e3:g} ms")

    def do_step(self, current_time, step_size):
        tau, d1, d2 = self.tau, self.d1, self.d2
        if not (math.isfinite(tau) and math.isfinite(d1) and math.isfinite(d2)):
            return self.bad_inputs(current_time)
        if self._client is None:
            return self.fail(f"doStep at t={current_time!r} s without a bench session")
        try:
            m = self._client.step(current_time, step_size, tau, d1, d2)
        except GatewayError as e:
            return self.fail(str(e))
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = m.theta1, m.dtheta1, m.theta2, m.dtheta2
        self.status, self.data_age = int(m.status), float(m.data_age)
        return True

    def terminate(self):
        self._close()

    def _close(self):
        c, self._client = self._client, None
        if c is not None:
            try:
                c.close()
            except Exception:  # best effort (also runs from __del__ at interpreter teardown)
                pass

    def __del__(self):
        self._close()
