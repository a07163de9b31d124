"""The registered hardware targets, found through the entry-point group `snn_deploy.targets`.

A package adds a target by declaring, in its pyproject.toml,

    [project.entry-points."snn_deploy.targets"]
    mychip = "mypackage.target:MyChipTarget"

where the object is a `hw_targets.target.Target` subclass (or instance). snn-deploy's own Loihi and
TrueNorth targets are registered the same way. A target whose entry point fails to load is
reported when it is asked for, and does not hide the others.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from pathlib import Path

from hw_targets.deployment import EXPORT_FILE, GRAPH_ONLY, Deployment, read_deployment, verify_files
from hw_targets.errors import TargetError
from hw_targets.target import Target

GROUP = "snn_deploy.targets"

_loaded: dict[str, Target] | None = None
_broken: dict[str, str] = {}


def _load_entry_points() -> dict[str, Target]:
    found: dict[str, Target] = {}
    _broken.clear()
    for point in sorted(entry_points(group=GROUP), key=lambda p: p.name):
        try:
            obj = point.load()
            target = obj() if isinstance(obj, type) else obj
        except Exception as exc:      # a broken plug-in must not take the others down
            _broken[point.name] = f"{point.value}: {type(exc).__name__}: {exc}"
            continue
        if not isinstance(target, Target):
            _broken[point.name] = f"{point.value} is not a hw_targets.target.Target"
            continue
        if target.name != point.name:
            _broken[point.name] = f"{point.value} calls itself {target.name!r}"
            continue
        found[point.name] = target
    return found


def targets() -> dict[str, Target]:
    """Every registered target by name (loaded on first use)."""
    global _loaded
    if _loaded is None:
        _loaded = _load_entry_points()
    return dict(_loaded)


def target_names() -> list[str]:
    return sorted(targets())


def broken() -> dict[str, str]:
    """Entry points that failed to load: name -> why."""
    targets()
    return dict(_broken)


def get_target(name: str) -> Target:
    """The target registered as `name`; TargetError listing the registered ones otherwise."""
    found = targets()
    if name in found:
        return found[name]
    if name in _broken:
        raise TargetError(f"target {name!r} failed to load ({_broken[name]})")
    raise TargetError(f"unknown target {name!r}; registered: {', '.join(sorted(found)) or 'none'}")


def register(target: Target) -> None:
    """Add a target at run time (beside the entry points), replacing one of the same name."""
    targets()
    _loaded[target.name] = target


def unregister(name: str) -> None:
    targets()
    _loaded.pop(name, None)


def reload() -> None:
    """Forget the loaded targets; the next call reads the entry points again."""
    global _loaded
    _loaded = None


def open_export(source: str | Path, input_shape: tuple[int, ...] | None = None,
                reset_interval: int | None = None) -> tuple[Target, Deployment]:
    """The target and deployment record of an export directory, or of a foreign file a target recognises.

    input_shape and reset_interval say how to run a foreign file that states neither (a lava-dl netx file
    without an input layer, run with netx's reset_interval); an export directory states both, so a value
    that contradicts it is refused.
    """
    source = Path(source)
    if not source.exists():
        raise TargetError(f"{source} does not exist")
    if source.is_dir() and (source / EXPORT_FILE).is_file():
        deployment = read_deployment(source)
        verify_files(source, deployment)
        if deployment.target == GRAPH_ONLY:
            raise TargetError(f"{source} holds the NIR graph only (exported with --target {GRAPH_ONLY}); "
                              f"export it for a target to simulate it")
        if input_shape is not None and deployment.input_shape is not None and \
                tuple(input_shape) != tuple(deployment.input_shape):
            raise TargetError(f"{source}: the export takes input shape {list(deployment.input_shape)}, "
                              f"the input shape given is {list(input_shape)}")
        if reset_interval is not None and int(reset_interval) != deployment.reset_interval:
            raise TargetError(f"{source}: the export resets its state every {deployment.reset_interval} steps "
                              f"(0: never), fixed at export; --reset-interval {reset_interval} contradicts it")
        return get_target(deployment.target), deployment
    for target in targets().values():
        if target.recognises(source):
            return target, Deployment.for_file(target.name, source, input_shape, reset_interval or 0)
    raise TargetError(f"{source}: no {EXPORT_FILE} (not an export directory) and no registered target reads it")
