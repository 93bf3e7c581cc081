"""Messages as YAML-like text for ``needle echo`` (rosidl_runtime_py is not
available as a wheel, so this walks the generated classes' field tables)."""

from __future__ import annotations

from typing import Any

__all__ = ["message_to_text", "message_to_dict"]


def message_to_dict(msg: Any) -> Any:
    """A generated ROS message -> nested dicts/lists of plain values."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_to_dict(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ == "array" or hasattr(msg, "tolist"):
        seq = msg.tolist() if hasattr(msg, "tolist") else list(msg)
        return [message_to_dict(v) for v in seq]
    if isinstance(msg, bytes):
        return list(msg)
    return msg


def _lines(value: Any, indent: str) -> list[str]:
    out: list[str] = []
    if isinstance(value, dict):
        for k, v in value.items():
            if isinstance(v, dict) and v:
                out.append(f"{indent}{k}:")
                out += _lines(v, indent + "  ")
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                out.append(f"{indent}{k}:")
                for item in v:
                    sub = _lines(item, indent + "  ")
                    sub[0] = indent + "- " + sub[0].lstrip()
                    out += sub
            else:
                out.append(f"{indent}{k}: {v!r}" if isinstance(v, str) else f"{indent}{k}: {v}")
    else:
        out.append(f"{indent}{value}")
    return out


def message_to_text(msg: Any) -> str:
    return "\n".join(_lines(message_to_dict(msg), ""))
