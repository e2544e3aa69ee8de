"""Hardware gateway: the IWGP/2 wire protocol, a client for it and the virtual test bench.

* :mod:`~iwip_fmu.gateway.protocol` - datagram layouts, HMAC-SHA256 tags, anti-replay window, counters, keys;
* :mod:`~iwip_fmu.gateway.client` - :class:`client.GatewayClient`, used by the ``HardwareGateway`` FMU;
* :mod:`~iwip_fmu.gateway.bench` - ``iwip-fmu bench``, the virtual bench serving the core :class:`~iwip_fmu.model.plant.Plant`.

See ``docs/gateway-protocol.md``.
"""
