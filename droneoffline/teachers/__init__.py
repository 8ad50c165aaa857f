"""Teachers named by spec strings: ``pid``, ``pid:std=0.1``, ``random``."""

from __future__ import annotations

from collections.abc import Callable

from droneoffline.errors import DroneOfflineError
from droneoffline.teachers.base import Teacher
from droneoffline.teachers.pid import PIDTeacher
from droneoffline.teachers.random import RandomTeacher


class TeacherSpecError(DroneOfflineError):
    """A teacher spec string that names no teacher or has malformed arguments."""


def _number(spec: str, key: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise TeacherSpecError(
            f"malformed teacher spec {spec!r}: {key} must be a number, got {value!r}"
        ) from None


def _parse_kwargs(
    spec: str, args: str, allowed: dict[str, Callable[[str, str, str], object]]
) -> dict[str, object]:
    out: dict[str, object] = {}
    if not args:
        return out
    for item in args.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise TeacherSpecError(f"malformed teacher spec {spec!r}: expected key=value, got {item!r}")
        if key not in allowed:
            raise TeacherSpecError(
                f"malformed teacher spec {spec!r}: unknown argument {key!r}; valid: {', '.join(allowed)}"
            )
        out[key] = allowed[key](spec, key, value.strip())
    return out


def _make_pid(spec: str, args: str) -> Teacher:
    kwargs = _parse_kwargs(spec, args, {"std": _number, "action_scale": _number})
    try:
        return PIDTeacher(**kwargs)  # type: ignore[arg-type]
    except ValueError as err:
        raise TeacherSpecError(f"malformed teacher spec {spec!r}: {err}") from None


def _make_random(spec: str, args: str) -> Teacher:
    if args:
        raise TeacherSpecError(f"malformed teacher spec {spec!r}: random takes no arguments")
    return RandomTeacher()


def _make_sac(spec: str, args: str) -> Teacher:
    if not args:
        raise TeacherSpecError(f"malformed teacher spec {spec!r}: expected sac:PATH to a checkpoint")
    from droneoffline.teachers.sac import SACTeacher  # noqa: PLC0415  (imports torch)

    try:
        return SACTeacher(args)
    except (OSError, ValueError, KeyError, RuntimeError) as err:
        raise TeacherSpecError(f"teacher spec {spec!r} does not load: {err}") from None


_FACTORIES: dict[str, Callable[[str, str], Teacher]] = {
    "pid": _make_pid,
    "random": _make_random,
    "sac": _make_sac,
}
TEACHERS: tuple[str, ...] = tuple(_FACTORIES)


def register_teacher(name: str, factory: Callable[[str, str], Teacher]) -> None:
    """Add a teacher kind; ``factory(spec, args)`` gets the whole spec and the part after ':'."""
    _FACTORIES[name] = factory


def make_teacher(spec: str) -> Teacher:
    """Build a teacher from its spec string, ``NAME`` or ``NAME:ARGS``."""
    name, _, args = spec.strip().partition(":")
    factory = _FACTORIES.get(name)
    if factory is None:
        raise TeacherSpecError(f"unknown teacher {name!r} in spec {spec!r}; valid: {', '.join(_FACTORIES)}")
    return factory(spec, args)


__all__ = [
    "TEACHERS",
    "PIDTeacher",
    "RandomTeacher",
    "Teacher",
    "TeacherSpecError",
    "make_teacher",
    "register_teacher",
]
