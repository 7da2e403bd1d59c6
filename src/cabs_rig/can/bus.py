"""Opening a python-can bus from command-line options, and frame helpers.

Any python-can interface is taken by name (``virtual``, ``socketcan``, ``pcan``,
``kvaser``, ...): the bus returned is python-can's own :class:`can.BusABC`, not a wrapper.
python-can's config files (``~/.canrc``, ``/etc/can.conf``, ...) and its environment
(``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG``) are read only when
asked for with ``--can-config [FILE]``: on a rig PC they name real hardware, so they must
never be picked up silently. Without it the default is the in-process ``virtual``
interface on channel ``cabs-rig``.
"""

from __future__ import annotations

import argparse
from collections.abc import Collection, Iterable, Mapping
from pathlib import Path
from typing import Any

import can

from cabs_rig.can.codec import Codec, Decoded, load_codec
from cabs_rig.errors import BusOpenError

__all__ = [
    "DEFAULT_CHANNEL",
    "DEFAULT_INTERFACE",
    "add_bus_arguments",
    "decode_message",
    "encode_message",
    "open_bus",
    "receive_filters",
]

DEFAULT_INTERFACE = "virtual"
DEFAULT_CHANNEL = "cabs-rig"
_STANDARD_MASK = 0x7FF


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``-i/--interface``, ``-c/--channel``, ``-b/--bitrate`` and ``--can-config [FILE]``.

    Their values land in ``interface``, ``channel``, ``bitrate`` and ``can_config`` (``None``
    when not given, ``True`` for ``--can-config`` without a file); :func:`open_bus` takes
    the namespace.
    """
    group = parser.add_argument_group("CAN bus")
    group.add_argument(
        "-i", "--interface", metavar="NAME",
        help=f"python-can interface (virtual, socketcan, pcan, kvaser, ...; default "
             f"{DEFAULT_INTERFACE} unless --can-config is given)")
    group.add_argument(
        "-c", "--channel", metavar="CHANNEL",
        help=f"interface channel, e.g. can0, PCAN_USBBUS1 (default for virtual: {DEFAULT_CHANNEL})")
    group.add_argument(
        "-b", "--bitrate", type=int, metavar="BIT/S",
        help="bit rate in bit/s (default: the DBC's Baudrate, 1000000)")
    group.add_argument(
        "--can-config", nargs="?", const=True, default=None, metavar="FILE",
        help="also read python-can's configuration: FILE, or without FILE its default files, "
             "plus its CAN_* environment variables (options given here take precedence)")


def receive_filters(frame_ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can receive filters that pass exactly the 11-bit ``frame_ids``."""
    return [{"can_id": i, "can_mask": _STANDARD_MASK, "extended": False} for i in sorted(set(frame_ids))]


def open_bus(
    args: argparse.Namespace | None = None,
    *,
    interface: str | None = None,
    channel: Any = None,
    bitrate: int | None = None,
    can_config: str | Path | bool | None = None,
    receive_ids: Collection[int] | None = None,
    codec: Codec | None = None,
    **bus_kwargs: Any,
) -> can.BusABC:
    """Open the python-can bus the options name, with receive filters for ``receive_ids``.

    Options come from ``args`` (as made by :func:`add_bus_arguments`); keyword arguments
    given here override them. ``can_config`` is ``None`` (python-can's config files and
    environment are not read), ``True`` (its default files and environment) or a file
    path (that file and the environment). ``bitrate`` defaults to the DBC's ``Baudrate``;
    ``receive_ids`` ``None`` receives every frame. Extra ``bus_kwargs`` go to the backend
    (e.g. ``receive_own_messages``). The caller shuts the bus down (it is a context
    manager). Raises :class:`BusOpenError` with a one-line message if it cannot be opened.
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
    if receive_ids is not None:
        config["can_filters"] = receive_filters(receive_ids)

    if can_config is None or can_config is False:
        config.setdefault("interface", DEFAULT_INTERFACE)
        if config["interface"] == DEFAULT_INTERFACE:
            config.setdefault("channel", DEFAULT_CHANNEL)
        source = "command line"
    else:
        config, source = _with_python_can_config(config, can_config)

    if "bitrate" not in config:
        config["bitrate"] = (codec or load_codec()).baudrate
    name = config.pop("interface")
    where = f"CAN interface '{name}'" + (f" channel {config['channel']!r}" if config.get("channel") is not None else "")
    try:
        return can.Bus(interface=name, ignore_config=True, **config)
    except NotImplementedError as err:  # unknown name, or its module cannot be imported
        known = ", ".join(sorted(can.VALID_INTERFACES))
        if name not in can.VALID_INTERFACES:
            raise BusOpenError(f"cannot open {where} (from {source}): unknown interface; "
                               f"known: {known}") from err
        raise BusOpenError(f"cannot open {where} (from {source}): {_one_line(err)}") from err
    except (can.CanError, ValueError, TypeError, OSError, ImportError) as err:
        raise BusOpenError(f"cannot open {where} (from {source}): {_one_line(err)}") from err


def _with_python_can_config(config: dict[str, Any], can_config: str | Path | bool) -> tuple[dict[str, Any], str]:
    path: Path | None = None
    if can_config is not True:
        path = Path(can_config)
        if not path.is_file():
            raise BusOpenError(f"python-can config file {path} does not exist")
    source = f"python-can config {path}" if path else "python-can config files and environment"
    try:
        merged = dict(can.util.load_config(path=path, config=config))
    except NotImplementedError as err:  # no interface named, or an unknown one
        named = (config.get("interface") or can.util.load_environment_config().get("interface")
                 or can.util.load_file_config(path).get("interface"))
        if not named:
            raise BusOpenError(f"{source} name no interface (give -i/--interface)") from err
        raise BusOpenError(f"cannot open CAN interface '{named}' (from {source}): unknown interface; "
                           f"known: {', '.join(sorted(can.VALID_INTERFACES))}") from err
    except (ValueError, TypeError, KeyError) as err:
        raise BusOpenError(f"{source}: {_one_line(err)}") from err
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
