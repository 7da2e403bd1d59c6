"""A resolved config as a value: :class:`Config` (the nested mapping, where it came from,
where each key's value came from, its hashes and its road), the packaged default tree, and
the dotted-key helpers over a tree (:func:`flatten`, :func:`set_key`)."""

from __future__ import annotations

import copy
import functools
import hashlib
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from cabs_rig.config.spec import CALIBRATION_FIELDS, PRESET_KEYS, RIG_SECTIONS
from cabs_rig.config.yamlfile import parse_yaml
from cabs_rig.contract import short_hash

DEFAULT_CONFIG_NAME = "paper.yaml"


def default_config_path() -> Path:
    """The default config shipped in the package (identical to ``rig_configs/paper.yaml``)."""
    return Path(str(resources.files("cabs_rig") / "data" / DEFAULT_CONFIG_NAME))


def flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A tree's leaves by dotted key (the road presets kept whole, as one leaf)."""
    flat: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and key != "road_presets":
            flat.update(flatten(v, key + "."))
        else:
            flat[key] = v
    return flat



@functools.lru_cache(maxsize=1)
def default_text() -> str:
    """The packaged default config's text (read once)."""
    return default_config_path().read_text()


@functools.lru_cache(maxsize=1)
def _default_tree() -> dict[str, Any]:
    tree: dict[str, Any] = parse_yaml(default_text())
    return tree


def default_tree() -> dict[str, Any]:
    """A fresh copy of the packaged default config's tree (parsed once: PyYAML takes 0.12 s
    over it, a copy 1 ms; every ``config.load`` starts from it)."""
    return copy.deepcopy(_default_tree())


def set_key(tree: dict[str, Any], key: str, value: Any) -> None:
    """Set a dotted key in a nested mapping (the key must already exist)."""
    parts = key.split(".")
    node = tree
    for part in parts[:-1]:
        node = node[part]
    node[parts[-1]] = value


@dataclass
class Config:
    """A validated config: ``data`` the nested mapping after ``--set``, ``source`` where it
    came from, ``origins`` where each dotted key's value came from (``default``, a file, or
    ``--set``)."""

    data: dict[str, Any]
    source: str
    origins: dict[str, str] = field(default_factory=dict)

    def get(self, key: str) -> Any:
        node: Any = self.data
        for part in key.split("."):
            node = node[part]
        return node

    def canonical_json(self) -> str:
        """The resolved config as canonical JSON (sorted keys), the input of :meth:`hash`."""
        return json.dumps(self.data, sort_keys=True, separators=(",", ":"))

    def hash(self) -> str:
        """SHA-256 of the resolved config (hex)."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def rig_side(self) -> dict[str, Any]:
        """The part of the config that the rig's hardware side is built from."""
        return {k: self.data[k] for k in RIG_SECTIONS}

    def rig_hash(self) -> int:
        """16-bit hash of the rig side, as ``RigInfo.config_hash`` carries it."""
        return rig_hash_of(self.data)

    def road_name(self) -> str:
        """The road preset's name, or ``custom`` when a Kiencke-Daiss value overrides it."""
        if any(self.get(f"road.{k}") is not None for k in PRESET_KEYS):
            return "custom"
        return str(self.get("road.surface"))

    def road_description(self) -> str:
        """The road with its changes in words: ``wet``, or ``wet → dry at 1 s`` (or ``at 30 km/h``;
        a custom road by its friction)."""
        start = self.road_name()
        if start == "custom":
            t = self.road_triple()
            start = f"peak mu {t['peak_mu']:g}, locked mu {t['locked_mu']:g}"
        parts = [start]
        for e in self.get("road.profile"):
            custom = {k: e[k] for k in PRESET_KEYS if k in e}
            if custom:
                t = self.road_triple(e.get("surface", self.get("road.surface")), custom)
                what = f"peak mu {t['peak_mu']:g}, locked mu {t['locked_mu']:g}"
            else:
                what = str(e.get("surface", self.get("road.surface")))
            at = f"{float(e['t_s']):g} s" if "t_s" in e else f"{float(e['speed_kmh']):g} km/h"
            parts.append(f"{what} at {at}")
        return " → ".join(parts)

    def road_triple(self, surface: str | None = None, overrides: dict[str, Any] | None = None) -> dict[str, float]:
        """Kiencke-Daiss ``(peak_slip, peak_mu, locked_mu)`` of the start road (or of a profile entry)."""
        presets = self.data["road_presets"]
        if overrides is None:
            overrides = {k: self.get(f"road.{k}") for k in PRESET_KEYS}
        base = dict(presets[surface or self.get("road.surface")])
        for k, v in overrides.items():
            if v is not None:
                base[k] = float(v)
        return base


def rig_hash_of(tree: dict[str, Any]) -> int:
    """16-bit hash of a config tree's rig side (:data:`RIG_SECTIONS` present in it), as
    ``RigInfo.config_hash`` carries it: a recorded tree gives the hash its rig reported."""
    side = {k: tree[k] for k in RIG_SECTIONS if k in tree}
    sensors = (side.get("rig") or {}).get("sensors")
    if isinstance(sensors, dict):  # the calibration records are the lab's paperwork, not the rig's config
        side["rig"] = {**side["rig"], "sensors": {
            k: ({f: x for f, x in v.items() if f not in CALIBRATION_FIELDS} if isinstance(v, dict) else v)
            for k, v in sensors.items()}}
    return short_hash(json.dumps(side, sort_keys=True, separators=(",", ":")).encode())


def expected_rig_hash(tree: dict[str, Any]) -> int:
    """The rig config hash a host running ``tree`` expects (``loop.expect_config_hash`` when
    set, else the tree's own rig side)."""
    given = (tree.get("loop") or {}).get("expect_config_hash")
    return int(given) if given is not None else rig_hash_of(tree)

