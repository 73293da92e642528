"""Reading the YAML configuration file, locating errors in it, and applying command-line overrides
(and the environment's token, :func:`resolve_token`).

Every problem is a ``UsageError`` whose message is one line with the place:
``daemon.yaml:7:5: cameras[0].fps: Input should be greater than 0``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, SecretStr, ValidationError

from service.config.model import CameraConfig, DaemonConfig, HttpConfig
from service.errors import UsageError

M = TypeVar("M", bound=BaseModel)

TOKEN_ENV = "OCCUPANCY_TOKEN"
"""The API token from the environment; it overrides ``http.token`` (keeps it out of the file)."""


def resolve_token(config: HttpConfig) -> SecretStr | None:
    """The token in force: the environment's, else the config's; ``None`` when neither is set."""
    env = os.environ.get(TOKEN_ENV, "").strip()
    if env:
        return SecretStr(env)
    return config.token


def read_config_text(path: str | Path) -> str:
    """The text of the configuration file ``path``; ``UsageError`` naming it when it cannot be read."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise UsageError(f"{path}: cannot read: {err}") from None


def parse_yaml_model(text: str, source: str, model: type[M], *, shape: str, empty_ok: bool = False) -> M:
    """Validate YAML ``text`` as ``model``; errors are ``UsageError`` with ``source:line:col``.

    ``shape`` ends the message for a file that is not a mapping ("the file must be ..."); an empty
    file means all defaults when ``empty_ok``.
    """
    loader = yaml.SafeLoader(text)
    try:  # parsed once: the node tree locates errors, the data is constructed from it
        root = loader.get_single_node()
        data = loader.construct_document(root) if root is not None else None
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        raise UsageError(f"{where}: invalid YAML: {err.problem or err}") from None
    except yaml.YAMLError as err:
        raise UsageError(f"{source}: invalid YAML: {err}") from None
    finally:
        loader.dispose()
    if data is None and empty_ok:
        data = {}
    if not isinstance(data, dict):
        raise UsageError(f"{source}:1:1: the file must be {shape}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise UsageError(describe_error(err, root, source)) from None


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate ``path``; ``UsageError`` with file:line:column on the first problem."""
    return parse_config(read_config_text(path), str(path))


def parse_config(text: str, source: str = "<config>") -> DaemonConfig:
    """Validate YAML ``text``; ``source`` names it in error messages."""
    return parse_yaml_model(
        text, source, DaemonConfig, shape="a mapping of sections (cameras, model, ...)", empty_ok=True
    )


def describe_error(err: ValidationError, root: yaml.Node | None, source: str) -> str:
    """The first error of ``err`` as ``source:line:col: dotted.path: message``."""
    errors = err.errors()
    # An unknown key (often a misspelt one) explains the "missing" error beside it: report it first.
    first = next((e for e in errors if e.get("type") == "extra_forbidden"), errors[0])
    loc = tuple((first.get("ctx") or {}).get("loc") or first.get("loc", ()))  # ``located_error``
    dotted = dotted_path(loc)
    node = find_node(root, loc, key=first.get("type") == "extra_forbidden") if root is not None else None
    where = node_location(source, node)
    message = first.get("msg", "invalid value")
    if first.get("type") == "extra_forbidden":
        message = "unknown key"
    elif first.get("type") == "missing":
        message = "required key is missing"
    return f"{where}: {dotted or '(top level)'}: {message}"


def node_location(source: str, node: yaml.Node | None) -> str:
    """``source:line:col`` of ``node`` (1-based), or ``source`` alone without one."""
    return source if node is None else f"{source}:{node.start_mark.line + 1}:{node.start_mark.column + 1}"


def dotted_path(loc: Sequence[Any]) -> str:
    """``('cameras', 0, 'roi', 'circle', 'r')`` -> ``cameras[0].roi.r`` (union tags dropped)."""
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("circle", "polygon") and i > 0 and loc[i - 1] == "roi":
            continue
        else:
            out += f".{part}" if out else str(part)
    return out


def find_node(root: yaml.Node, loc: Sequence[Any], *, key: bool = False) -> yaml.Node | None:
    """The YAML node at ``loc`` (its key's node when ``key``; the nearest parent if absent)."""
    node = root
    for i, part in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(node, yaml.MappingNode):
            for key_node, value in node.value:
                if key_node.value == str(part):
                    if last and (key or not isinstance(value, yaml.ScalarNode)):
                        return key_node
                    node = value
                    break
            else:
                if isinstance(part, str) and part in ("circle", "polygon"):
                    continue  # discriminated-union tag: not a key in the file
                return node
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if 0 <= part < len(node.value):
                node = node.value[part]
            else:
                return node
        else:
            return node
    return node


def parse_host_port(text: str, flag: str = "--http") -> tuple[str, int]:
    """``"127.0.0.1:8080"`` -> ``("127.0.0.1", 8080)``; ``"[::1]:80"`` and ``":8080"`` too."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UsageError(f"{flag} {text}: expected HOST:PORT with a port 0-65535")
    host = host.strip("[]") or "127.0.0.1"
    return host, int(port)


def apply_overrides(
    config: DaemonConfig,
    *,
    sources: Sequence[str] = (),
    loop: bool = False,
    http: str | None = None,
    zenoh_listen: Sequence[str] = (),
    zenoh_connect: Sequence[str] = (),
    data_dir: str | Path | None = None,
    rtsp: str | None = None,
    mqtt: str | None = None,
) -> DaemonConfig:
    """A copy of ``config`` with command-line flags applied (flags win over the file).

    ``sources`` replace the file's cameras with ``cam0``, ``cam1``, ... in order; ``loop`` makes
    every camera loop; ``zenoh_listen``/``zenoh_connect`` replace the file's endpoint lists; ``rtsp``
    (``HOST:PORT``) turns the RTSP server on there; ``mqtt`` (``HOST:PORT``) turns MQTT publishing on
    to the broker there.
    """
    data = config.model_dump(mode="python")
    try:
        if sources:
            data["cameras"] = [
                CameraConfig(id=f"cam{i}", source=s).model_dump() for i, s in enumerate(sources)
            ]
        if loop:
            for camera in data["cameras"]:
                camera["loop"] = True
        if http is not None:
            host, port = parse_host_port(http)
            data["http"]["host"], data["http"]["port"] = host, port
        if zenoh_listen:
            data["zenoh"]["listen"] = list(zenoh_listen)
        if zenoh_connect:
            data["zenoh"]["connect"] = list(zenoh_connect)
        if data_dir is not None:
            data["data_dir"] = Path(data_dir)
        if rtsp is not None:
            host, port = parse_host_port(rtsp, "--rtsp")
            # ":8554": the HTTP host
            data["rtsp"].update(enabled=True, host=host if rtsp.rpartition(":")[0] else None, port=port)
        if mqtt is not None:
            host, port = parse_host_port(mqtt, "--mqtt")
            data["mqtt"].update(enabled=True, host=host, port=port)
        return DaemonConfig.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        raise UsageError(f"command line: {dotted_path(first.get('loc', ()))}: {first.get('msg')}") from None
