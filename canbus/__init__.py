"""A real machine on a CAN bus: the digloop gateway's frames (`canbus.codec`, the DBC
``canbus/digloop_gateway.dbc``) and `CanMachine`, a `controller.types.Machine` over them
(`canbus.machine`). `canbus.gateway` puts the simulator behind the same frames.

Needs the optional extra ``pip install ".[can]"`` (python-can, cantools).
"""

from .codec import CONTROLLER_SA, GATEWAY_SA, FrameCodec, bus_load
from .machine import BUS_FAULT_KINDS, BusFault, CanMachine, GatewayStatus, ListenOnlyError

__all__ = ["BUS_FAULT_KINDS", "CONTROLLER_SA", "GATEWAY_SA", "BusFault", "CanMachine", "FrameCodec", "GatewayStatus",
           "ListenOnlyError", "bus_load"]
