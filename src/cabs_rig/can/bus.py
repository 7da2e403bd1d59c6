"""Opening a python-can bus from command-line options, and frame helpers.

Any python-can interface is taken by name (``virtual``, ``socketcan``, ``pcan``,
``kvaser``, ...): the bus returned is python-can's own :class:`can.BusABC`, not a wrapper
(``virtual``: :class:`VirtualBus`, python-can's with a cheaper copy of each frame sent).
python-can's config files (``~/.canrc``, ``/etc/can.conf``, ...) and its environment
(``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) are read only when
asked for with ``--can-config [FILE]``: on a rig PC they name real hardware, so they must
never be picked up silently. Without it the default is the in-process ``virtual``
interface on channel ``cabs-rig``.
"""

from __future__ import annotations

import argparse
import difflib
import queue
import time
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from can.interfaces import virtual as _virtual

import can
from cabs_rig.can.codec import Codec, Decoded, load_codec
from cabs_rig.errors import BusOpenError, UsageError

__all__ = [
    "BusTarget",
    "DEFAULT_CHANNEL",
    "DEFAULT_INTERFACE",
    "VirtualBus",
    "add_bus_arguments",
    "check_arm",
    "decode_message",
    "encode_message",
    "interface_hint",
    "open_bus",
    "receive_filters",
    "resolve_bus",
]

from cabs_rig.can.options import DEFAULT_CHANNEL, DEFAULT_INTERFACE, add_bus_arguments  # noqa: E402

#: Interfaces whose receive filters python-can hands to the kernel (or hardware). On every
#: other interface python-can filters in software inside ``BusABC.recv``, and there
#: ``recv(timeout=0)`` returns ``None`` at the first frame its filter rejects although more
#: frames wait behind it: on the virtual bus one foreign frame held the rig's measurement
#: back a whole cycle (found by the fuzz test). There the node's
#: :class:`~cabs_rig.can.node.Receiver` applies the same filter itself, after ``recv``.
KERNEL_FILTERED = frozenset({"socketcan"})
_STANDARD_MASK = 0x7FF


#: Names a technician types for an adapter that python-can calls otherwise.
ALIASES = {"peak": "pcan", "peakcan": "pcan", "pcan-usb": "pcan", "pcan_usb": "pcan", "pcanbasic": "pcan",
           "peak_usb": "socketcan", "vcan": "socketcan", "can": "socketcan", "can0": "socketcan",
           "linux": "socketcan", "kvaser_usb": "kvaser", "canlib": "kvaser", "leaf": "kvaser", "xl": "vector",
           "vxlapi": "vector", "lawicel": "slcan", "canable": "slcan", "candlelight": "gs_usb", "candle": "gs_usb",
           "gsusb": "gs_usb", "gs-usb": "gs_usb", "ixxat-vci": "ixxat"}


def interface_hint(name: str) -> str:
    """`` (did you mean pcan?)`` for a name python-can does not know, or ``""``."""
    known = sorted(can.VALID_INTERFACES)
    near = ALIASES.get(name.lower()) or next(iter(difflib.get_close_matches(name.lower(), known, n=1, cutoff=0.6)),
                                             None)
    return f" (did you mean {near}?)" if near else ""


def _unknown_interface(name: str, where: str) -> UsageError:
    return UsageError(f"cannot open {where}: unknown interface{interface_hint(name)}; known: "
                      f"{', '.join(sorted(can.VALID_INTERFACES))}")


def receive_filters(frame_ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can receive filters that pass exactly the 11-bit ``frame_ids``."""
    return [{"can_id": i, "can_mask": _STANDARD_MASK, "extended": False} for i in sorted(set(frame_ids))]


@dataclass(frozen=True)
class BusTarget:
    """The bus a command will open, resolved from its options before anything opens.

    ``interface`` and ``channel`` are python-can's (after its config files when
    ``--can-config`` was given), ``config`` the keyword arguments for :func:`can.Bus`,
    ``source`` where they came from (``command line`` or a python-can config).
    """

    interface: str
    channel: Any
    config: dict[str, Any]
    source: str
    from_python_can_config: bool

    @property
    def real(self) -> bool:
        """Can frames on this bus reach hardware? Everything but python-can's in-process
        ``virtual`` interface named on the command line (a bus that python-can's config
        names is treated as real, whatever it says)."""
        return self.interface != DEFAULT_INTERFACE or self.from_python_can_config

    @property
    def virtual(self) -> bool:
        """python-can's in-process ``virtual`` interface (the only one the embedded prototype may use)."""
        return self.interface == DEFAULT_INTERFACE

    def describe(self) -> str:
        """``interface:channel`` as the recording's metadata names it."""
        return f"{self.interface}:{self.channel}" if self.channel is not None else self.interface


def resolve_bus(
    args: argparse.Namespace | None = None,
    *,
    interface: str | None = None,
    channel: Any = None,
    bitrate: int | None = None,
    can_config: str | Path | bool | None = None,
    receive_ids: Collection[int] | None = None,
    codec: Codec | None = None,
    **bus_kwargs: Any,
) -> BusTarget:
    """The :class:`BusTarget` the options name (see :func:`open_bus` for the options).

    Raises :class:`BusOpenError` if python-can's config cannot be read or names no
    interface.
    """
    if args is not None:
        interface = interface if interface is not None else getattr(args, "interface", None)
        channel = channel if channel is not None else getattr(args, "channel", None)
        bitrate = bitrate if bitrate is not None else getattr(args, "bitrate", None)
        can_config = can_config if can_config is not None else getattr(args, "can_config", None)

    config: dict[str, Any] = dict(bus_kwargs)
    if interface is not None:
        config["interface"] = interface
    if channel is not None:
        config["channel"] = channel
    if bitrate is not None:
        config["bitrate"] = bitrate

    from_config = not (can_config is None or can_config is False)
    if not from_config:
        config.setdefault("interface", DEFAULT_INTERFACE)
        if config["interface"] == DEFAULT_INTERFACE:
            config.setdefault("channel", DEFAULT_CHANNEL)
        source = "command line"
    else:
        assert can_config is not None and can_config is not False
        config, source = _with_python_can_config(config, can_config)

    if "bitrate" not in config:
        config["bitrate"] = (codec or load_codec()).baudrate
    name = str(config.pop("interface"))
    if name not in can.VALID_INTERFACES:  # a typo is a usage error before anything is measured or opened
        raise _unknown_interface(name, f"CAN interface '{name}' (from {source})")
    if receive_ids is not None and name in KERNEL_FILTERED:
        config["can_filters"] = receive_filters(receive_ids)
    return BusTarget(name, config.get("channel"), config, source, from_config)


def check_arm(target: BusTarget | argparse.Namespace, arm: bool, what: str = "frames sent on it move the rig") -> None:
    """The one arm rule of every command that puts frames on a bus: a real bus (see
    :attr:`BusTarget.real`) needs ``--arm``. ``target`` may be the unresolved options: a bus
    that python-can's config would name is real without reading the config. Raises
    :class:`UsageError` (exit 2)."""
    if arm:
        return
    iface: str | None
    if isinstance(target, BusTarget):
        real, iface, channel, from_config = target.real, target.interface, target.channel, target.from_python_can_config
    else:
        iface, channel = getattr(target, "interface", None), getattr(target, "channel", None)
        from_config = getattr(target, "can_config", None) not in (None, False)
        real = from_config or (iface or DEFAULT_INTERFACE) != DEFAULT_INTERFACE
    if not real:
        return
    if iface is None:
        where = "the interface python-can's config names"
    else:
        where = f"interface '{iface}'" + (f" channel {channel!r}" if channel is not None else "")
        if from_config:
            where += " (with python-can's config)"
    raise UsageError(f"{where} can reach real hardware: {what}: add --arm to confirm")


def open_bus(args: argparse.Namespace | BusTarget | None = None, **options: Any) -> can.BusABC:
    """Open the python-can bus the options name, with receive filters for ``receive_ids``.

    Options come from ``args`` (as made by :func:`add_bus_arguments`, or an already
    resolved :class:`BusTarget`); keyword ``options`` (those of :func:`resolve_bus`) override
    them.
    ``can_config`` is ``None`` (python-can's config files and environment are not read),
    ``True`` (its default files and environment) or a file path (that file and the
    environment). ``bitrate`` defaults to the DBC's ``Baudrate``; ``receive_ids`` ``None``
    receives every frame. Extra ``bus_kwargs`` go to the backend (e.g.
    ``receive_own_messages``). The caller shuts the bus down (it is a context manager).
    Raises :class:`BusOpenError` with a one-line message if it cannot be opened.
    """
    if isinstance(args, BusTarget):
        target = args
        config = dict(target.config)
        receive_ids = options.pop("receive_ids", None)
        if receive_ids is not None and target.interface in KERNEL_FILTERED:
            config["can_filters"] = receive_filters(receive_ids)
        options.pop("codec", None)
        config.update(options)
    else:
        target = resolve_bus(args, **options)
        config = dict(target.config)
    name, source = target.interface, target.source
    where = f"CAN interface '{name}'" + (f" channel {config['channel']!r}" if config.get("channel") is not None else "")
    try:
        if name == DEFAULT_INTERFACE:
            return VirtualBus(**config)  # what can.Bus(interface="virtual", ignore_config=True) makes, faster
        return can.Bus(interface=name, ignore_config=True, **config)
    except NotImplementedError as err:  # unknown name, or its module cannot be imported
        if name not in can.VALID_INTERFACES:
            raise _unknown_interface(name, f"{where} (from {source})") from err
        raise BusOpenError(f"cannot open {where} (from {source}): {_one_line(err)}") from err
    except Exception as err:  # noqa: BLE001 - backends raise anything; every failure to open is one line
        raise BusOpenError(f"cannot open {where} (from {source}): {_one_line(err)}") from err


class VirtualBus(_virtual.VirtualBus):
    """python-can's in-process ``virtual`` bus, each frame sent copied for its receivers field
    by field, where python-can's ``send`` calls ``copy.deepcopy`` (``Message.__deepcopy__``,
    which builds the same fields through the same constructor, and the payload's bytearray
    through ``copyreg``): a third of the bus's cost in a lockstep run, 11 % of a stop's CPU. The
    receivers get the same :class:`can.Message` as python-can's own would give them
    (``tests/can/test_can_bus.py`` compares them field by field); everything else is python-can's."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                               is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                               is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                               data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=bus_queue is not self.queue,
                               bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


def _with_python_can_config(config: dict[str, Any], can_config: str | Path | bool) -> tuple[dict[str, Any], str]:
    path: Path | None = None
    if not isinstance(can_config, bool):
        path = Path(can_config)
        if not path.is_file():
            raise UsageError(f"python-can config file {path} does not exist")
    source = f"python-can config {path}" if path else "python-can config files and environment"
    try:
        merged = dict(can.util.load_config(path=path, config=config))
    except NotImplementedError as err:  # no interface named, or an unknown one
        named = (config.get("interface") or can.util.load_environment_config().get("interface")
                 or can.util.load_file_config(path).get("interface"))
        if not named:
            raise UsageError(f"{source} name no interface (give -i/--interface)") from err
        raise _unknown_interface(str(named), f"CAN interface '{named}' (from {source})") from err
    except (ValueError, TypeError, KeyError) as err:
        raise UsageError(f"{source}: {_one_line(err)}") from err
    # load_config fills the required keys with None when nothing names them
    if merged.get("channel") is None:
        merged.pop("channel", None)
    if merged.get("bitrate") is None:
        merged.pop("bitrate", None)
    return merged, source


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


def encode_message(
    codec: Codec,
    name: str,
    values: Mapping[str, float],
    counter: int,
    *,
    not_available: Collection[str] = (),
    raw_override: Mapping[str, int] | None = None,
    allow_out_of_range: bool = False,
) -> can.Message:
    """A :class:`can.Message` of message ``name`` (see :meth:`MessageCodec.encode`)."""
    m = codec.message(name)
    data = m.encode(values, counter, not_available=not_available, raw_override=raw_override,
                    allow_out_of_range=allow_out_of_range)
    return can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False)


def decode_message(codec: Codec, msg: can.Message) -> Decoded | None:
    """The decoded frame, or ``None`` for an id that is not ours (or an extended/remote/
    error/FD frame). Raises :class:`~cabs_rig.errors.CodecError` for a wrong length."""
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
        return None
    m = codec.by_id.get(msg.arbitration_id)
    if m is None:
        return None
    return m.decode(msg.data)
