"""HardwareGateway: the IWIPPlant interface, served by a bench over IWGP/3 (docs/gateway-protocol.md).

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
a refused configuration, a lost reply after the bounded retries or, in real time, commands that
keep reaching the bench with a measurement older than its watchdog (R44c) fail the FMI call with
a logged ``fmi2Error`` message naming the cause; the call returns ``fmi2Error`` (see
``iwip_fmu.slave.fmi2``).
"""

import importlib
import math

CORE = "iwip_fmu"  # rewritten by iwip_fmu.export.builder to the vendored core package

_slave = importlib.import_module(CORE + ".slave.base")
_vars = importlib.import_module(CORE + ".model.variables")
Call = _slave.Call
P = importlib.import_module(CORE + ".gateway.protocol")
_client = importlib.import_module(CORE + ".gateway.client")
GatewayClient, GatewayError = _client.GatewayClient, _client.GatewayError

_CONFIG_NAMES = tuple(P.CONFIG_F64 + P.CONFIG_U32)


class HardwareGateway(_slave.AdapterSlave):
    """Gateway to a test bench (real or ``iwip-fmu bench``) with the IWIPPlant interface."""

    spec = _vars.GATEWAY

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._client: GatewayClient | None = None
        self._initial_outputs()

    def _initial_outputs(self) -> None:
        self.theta1, self.dtheta1 = float(self.theta1_0), float(self.dtheta1_0)
        self.theta2, self.dtheta2 = float(self.theta2_0), float(self.dtheta2_0)
        self.data_age = 0.0

    def enter_initialization_mode(self):
        if super().enter_initialization_mode() is not False:
            self._initial_outputs()

    def initialize(self):
        self._close()  # a re-initialised instance opens a new session (one GatewayClient per session)
        if not self.key_file:
            return self.fail(
                f"{self.call_name(Call.EXIT_INIT)}: parameter 'key_file' is empty: "
                "set it to the path of the key file shared with the bench"
            )
        try:
            key = P.load_key(self.key_file)
        except P.KeyFileError as e:
            return self.fail(f"{self.call_name(Call.EXIT_INIT)}: {e}")
        config = {k: getattr(self, k) for k in _CONFIG_NAMES} if self.send_config else None
        try:
            client = GatewayClient(
                self.host,
                self.port,
                key,
                mode=self.mode,
                step_timeout=self.step_timeout,
                retries=self.retries,
                config=config,
                stale_after=self.stale_after,
                key_label=f"key_file '{self.key_file}'",
            )
            del key
            ack = client.connect()
        except GatewayError as e:
            return self.fail(f"{self.call_name(Call.EXIT_INIT)}: handshake failed: {e}")
        self._client = client
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = ack.y0
        self.status = 0
        if config is not None and not ack.config_applied:
            self.log(
                f"{self.instance_name}: the bench ignored the plant parameters (a real bench keeps its physics)"
            )
        self.log(
            f"{self.instance_name}: session {client.session:08x} with bench {client.where}, "
            f"mode {P.Mode(self.mode).name.lower()}, tau limit {ack.tau_limit:g} N.m, "
            f"watchdog {ack.watchdog * 1e3:g} ms"
        )
        return True

    def step(self, current_time, step_size):
        tau, d1, d2 = self.tau, self.d1, self.d2
        if not (math.isfinite(tau) and math.isfinite(d1) and math.isfinite(d2)):
            return self.bad_inputs(current_time)
        if self._client is None:
            return self.fail(
                f"{self.call_name(Call.DO_STEP)} at t={current_time!r} s without a bench session"
            )
        try:
            m = self._client.step(current_time, step_size, tau, d1, d2)
        except GatewayError as e:
            return self.fail(f"{self.call_name(Call.DO_STEP)} at t={current_time!r} s: {e}")
        self.theta1, self.dtheta1, self.theta2, self.dtheta2 = (
            m.theta1,
            m.dtheta1,
            m.theta2,
            m.dtheta2,
        )
        self.status, self.data_age = int(m.status), float(m.data_age)
        return True

    def on_terminate(self):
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
