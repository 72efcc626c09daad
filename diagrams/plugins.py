"""Plug-ins by name: the class that a scenario's `planner.name`, `perception.name` or
`registration.name`, or a sweep's `--planners`, names. A name is one of

    an entry point of the kind's group ("pile_retrieval.planners", ".segmenters",
        ".estimators"): the built-ins (nbo, baseline, random; rgb2d; tps-rpm) are registered so
        in pyproject.toml, and any installed package may add its own;
    "package.module:Class": a class in an importable module;
    "path/to/file.py:Class": a class in a Python file. A relative path is made absolute
        (absolute_name) against the folder it is relative to: the scenario file's, or the
        working directory for a command line's name, before the name is written anywhere.

The kinds (KINDS), what their plug-ins subclass and how the episode builds them:

    planner    systems.planner.PlannerSystem (a user's: systems.user_planner.UserPlanner),
               Class(config, gripper); the planners that diagrams/episode.py wires by hand
               (nbo-task, oracle, scripted: PluginKind.wired) are no plug-ins;
    segmenter  systems.user_segmenter.UserSegmenter, Class(config, camera, target_color);
    estimator  systems.user_estimator.UserEstimator, Class(bag_size=..., config=...).

A plug-in's config: its class attribute `config_type`, a dataclass subclassing its kind's
config (PlannerConfig, SegmenterConfig, RegistrationConfig; the kind's own when it declares
none). The scenario's mapping of that kind (planner.config, perception, registration) is
parsed into it and checked as every other field is (diagrams/scenario.py), and the plug-in is
built with it.

A name that does not load, or a class that is no plug-in of its kind, raises
systems.checks.ConfigError, one line naming the field, what was looked for and where it was
looked for.
"""

import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import re
import sys
import traceback
from dataclasses import dataclass, field, is_dataclass
from pathlib import Path

from pile_retrieval.systems.checks import ConfigError


@dataclass(frozen=True)
class PluginKind:
    # The scenario field that names a plug-in of this kind.
    field: str
    # The entry point group its installed plug-ins are registered in.
    group: str
    # The class a plug-in subclasses ("module:Class", imported when a plug-in is checked: the
    # names alone need no pydrake), and the one a user's plug-in subclasses (for messages).
    base: str
    user_base: str
    # What its constructor is called with, positionally and by keyword
    # (inspect.Signature.bind checks a plug-in takes them).
    arguments: tuple
    # The scenario field of the mapping its config is parsed from, and the config class a
    # plug-in's config_type subclasses ("module:Class").
    config_field: str
    config_base: str
    keywords: tuple = ()
    # The built-in entry points (pyproject.toml registers the same): name -> "module:Class".
    # They are loaded from here when the installed metadata lacks them (an editable install
    # older than the entry points).
    builtins: dict = field(default_factory=dict)
    # Names the episode wires by hand, which are no plug-ins.
    wired: tuple = ()


KINDS = {
    "planner": PluginKind(
        field="planner.name",
        group="pile_retrieval.planners",
        base="pile_retrieval.systems.planner:PlannerSystem",
        user_base="pile_retrieval.systems.user_planner.UserPlanner",
        arguments=("config", "gripper"),
        config_field="planner.config",
        config_base="pile_retrieval.systems.plan_types:PlannerConfig",
        builtins={
            "nbo": "pile_retrieval.systems.planner:NextBestOption",
            "baseline": "pile_retrieval.systems.planner:BaselinePlanner",
            "random": "pile_retrieval.systems.random_planner:RandomPlanner",
        },
        wired=("nbo-task", "oracle", "scripted"),
    ),
    "segmenter": PluginKind(
        field="perception.name",
        group="pile_retrieval.segmenters",
        base="pile_retrieval.systems.user_segmenter:UserSegmenter",
        user_base="pile_retrieval.systems.user_segmenter.UserSegmenter",
        arguments=("config", "camera", "target_color"),
        config_field="perception",
        config_base="pile_retrieval.systems.segmenter_config:SegmenterConfig",
        builtins={"rgb2d": "pile_retrieval.systems.perception:Rgb2dSegmenter"},
    ),
    "estimator": PluginKind(
        field="registration.name",
        group="pile_retrieval.estimators",
        base="pile_retrieval.systems.user_estimator:UserEstimator",
        user_base="pile_retrieval.systems.user_estimator.UserEstimator",
        arguments=(),
        keywords=("bag_size", "config"),
        config_field="registration",
        config_base="pile_retrieval.systems.registration_config:RegistrationConfig",
        builtins={"tps-rpm": "pile_retrieval.systems.registration:TargetShapeEstimator"},
    ),
}


def is_file_name(name: str) -> bool:
    """Whether `name` names a class in a file ("path/to/file.py:Class")."""
    where = name.rpartition(":")[0]
    return where.endswith(".py") or "/" in where or "\\" in where


def absolute_name(name: str, base_dir) -> str:
    """`name` with a relative file path made absolute against base_dir (a folder); other
    names as they are."""
    if not is_file_name(name):
        return name
    where, _, attr = name.rpartition(":")
    return f"{(Path(base_dir) / Path(where).expanduser()).resolve()}:{attr}"


def short_name(name: str) -> str:
    """The name for tables: a file's name without its folder ("greedy_planner.py:Greedy")."""
    if not is_file_name(name):
        return name
    where, _, attr = name.rpartition(":")
    return f"{Path(where).name}:{attr}"


def file_part(name: str) -> str:
    """`name` as part of a file name (results' episode folders): itself when it holds only
    letters, digits, '-' and '_', else its short name so reduced and a hash of the whole
    name (two files of one name in two folders stay apart)."""
    if re.fullmatch(r"[A-Za-z0-9_-]+", name):
        return name
    safe = re.sub(r"[^A-Za-z0-9_-]+", "_", short_name(name)).strip("_")
    return f"{safe}-{hashlib.sha1(name.encode()).hexdigest()[:8]}"


def load_plugin(kind: str, name: str, base_dir=None) -> type:
    """The class `name` names (the module docstring), checked: a class, a subclass of the
    kind's base, built from the kind's arguments, with a config_type that fits the kind
    (config_type). A relative file path is taken against base_dir (default: the working
    directory). Raises ConfigError on the kind's field."""
    k = KINDS[kind]

    def bad(message: str) -> ConfigError:
        return ConfigError(k.field, f"is {name!r}: {message}")

    if not isinstance(name, str) or not name.strip():
        raise bad(_forms(k))
    where, sep, attr = name.rpartition(":")
    if not sep:
        obj, origin = _entry_point(k, name, bad), f"entry point {name!r} of {k.group}"
    elif not where or not re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*", attr):
        raise bad(_forms(k))
    elif is_file_name(name):
        path = Path(absolute_name(name, base_dir or Path.cwd()).rpartition(":")[0])
        obj, origin = _attribute(_file_module(path, bad), attr, str(path), bad), str(path)
    else:
        obj, origin = _attribute(_module(where, bad), attr, f"module {where}", bad), where
    _check_class(k, obj, f"{attr or name} of {origin}", bad)
    config_type(kind, obj, bad)
    return obj


def _forms(k: PluginKind) -> str:
    wired = f"{', '.join(k.wired)}, " if k.wired else ""
    return (
        f"allowed: {wired}an entry point of {k.group} ({', '.join(sorted(k.builtins))} "
        "built in), package.module:Class or path/to/file.py:Class"
    )


def _entry_point(k: PluginKind, name: str, bad):
    found = [ep for ep in importlib.metadata.entry_points(group=k.group) if ep.name == name]
    if not found and name in k.builtins:  # metadata older than the entry point
        module, _, attr = k.builtins[name].partition(":")
        return _attribute(_module(module, bad), attr, f"module {module}", bad)
    if not found:
        names = sorted(
            {ep.name for ep in importlib.metadata.entry_points(group=k.group)} | set(k.builtins)
        )
        raise bad(
            f"no entry point of that name in group {k.group!r} (installed: "
            f"{', '.join(names)}); {_forms(k)}"
        )
    try:
        return found[0].load()
    except Exception as e:  # noqa: BLE001 - a plug-in's own import error, in one line
        raise bad(
            f"entry point {found[0].value!r} of {k.group} does not load: {_one_line(e)}"
        ) from None


def _module(module: str, bad):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name is not None and (module == e.name or module.startswith(e.name + ".")):
            raise bad(
                f"no module {e.name!r} is importable by {sys.executable} (install the "
                "package, or name a file: path/to/file.py:Class)"
            ) from None
        raise bad(f"importing module {module!r} raised {_one_line(e)}") from None
    except Exception as e:  # noqa: BLE001 - a plug-in's own import error, in one line
        raise bad(f"importing module {module!r} raised {_one_line(e)}") from None


def _file_module(path: Path, bad):
    """The module of the Python file `path` (absolute), loaded once per process under a name
    of its own (its stem and a hash of its path)."""
    if not path.is_file():
        raise bad(f"no file {path}")
    name = f"pile_retrieval_plugin_{path.stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise bad(f"{path} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as e:  # noqa: BLE001 - a plug-in's own error, in one line
        del sys.modules[name]
        raise bad(f"loading {path} raised {_one_line(e)}") from None
    return module


def _attribute(module, attr: str, where: str, bad):
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            classes = sorted(
                n
                for n, v in vars(module).items()
                if inspect.isclass(v) and v.__module__ == module.__name__
            )
            defined = ", ".join(classes) or "none"
            raise bad(f"{where} defines no {attr!r} (classes defined there: {defined})")
        obj = getattr(obj, part)
    return obj


def _class_of(ref: str) -> type:
    """The class "module:Class" names."""
    module, _, cls = ref.partition(":")
    return getattr(importlib.import_module(module), cls)


def _check_class(k: PluginKind, obj, what: str, bad) -> None:
    module, _, cls = k.base.partition(":")
    base = _class_of(k.base)
    if not (inspect.isclass(obj) and issubclass(obj, base)):
        kind = "a class" if inspect.isclass(obj) else f"a {type(obj).__name__}"
        raise bad(f"{what} is {kind}, not a subclass of {module}.{cls} (subclass {k.user_base})")
    try:
        inspect.signature(obj).bind(*k.arguments, **{a: a for a in k.keywords})
    except TypeError:
        called = ", ".join((*k.arguments, *(f"{a}=..." for a in k.keywords)))
        raise bad(
            f"{what} cannot be built as {obj.__name__}({called}): its "
            f"signature is {inspect.signature(obj)}"
        ) from None
    except ValueError:  # no signature to read (a class of an extension module): let it be
        pass


def config_base(kind: str) -> type:
    """The config class of `kind` (PlannerConfig, SegmenterConfig, RegistrationConfig)."""
    return _class_of(KINDS[kind].config_base)


def config_type(kind: str, cls: type, bad=None) -> type:
    """The config class a plug-in `cls` of `kind` is built with: its `config_type` (a
    dataclass subclassing the kind's config), or the kind's config class when it declares
    none. Raises ConfigError on the kind's field (through `bad`, load_plugin's) otherwise."""
    k = KINDS[kind]
    base = config_base(kind)
    declared = getattr(cls, "config_type", None)
    if declared is None:
        return base
    if inspect.isclass(declared) and issubclass(declared, base) and is_dataclass(declared):
        return declared
    module, _, name = k.config_base.partition(":")
    message = (
        f"{cls.__name__}.config_type is {declared!r}, not a dataclass subclassing "
        f"{module}.{name} (the {k.config_field} mapping is parsed into it)"
    )
    raise bad(message) if bad else ConfigError(k.field, message)


def _one_line(e: BaseException) -> str:
    """An exception as one line: its type, message and where it was raised (file:line)."""
    tb = traceback.extract_tb(e.__traceback__)
    at = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    if isinstance(e, SyntaxError) and e.filename:
        at = f" at {Path(e.filename).name}:{e.lineno}"
    msg = " ".join(str(e).split())
    return f"{type(e).__name__}: {msg}{at}"
