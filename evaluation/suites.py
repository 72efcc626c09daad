"""Frozen benchmark suites (benchmarks/<name>.yaml): which piles a split holds, written out,
and one hash over all of it.

A suite file names, per split (`dev` to tune on, `test` to report on), its piles: `generated`
ones (make_piles' generator, evaluation/pile_layouts.pile_file: layout, seed, first index,
count, bag count and size ranges) and committed `scenarios` files (relative to the suite
file), each group with the trials to run ("100-109", "0", "0-4,100-109": a bare number is that
one trial). It is read as scenarios are: strict YAML, every field checked against the
dataclasses below, a bad one a SuiteError of one line naming the file and the field.

`Suite.scenarios(split)` is the list of (scenario file, trial) of a split; the generated piles
are written (deterministically: pile k of seed S is the same file for the same code) into
`cache_dir/<suite>/<group name>/pile_<k>.yaml`, with a piles.json beside them as make_piles
writes it (without the settled cover measurement). `Suite.content_hash()` is a sha256 over the
suite's canonical content (its typed fields, not its comments) and the content of every pile's
scenario file, and of the object specs, demonstrations and meshes a committed scenario names:
change one pile, or a generator parameter, and the hash changes.
"""

import dataclasses
import hashlib
import json
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_load_typed

from pile_retrieval.diagrams.scenario import ScenarioError, check_raw, promote_ints
from pile_retrieval.evaluation import pile_layouts
from pile_retrieval.evaluation.planners import Job, parse_trials
from pile_retrieval.evaluation.results_file import piles_json_text
from pile_retrieval.models.strict_yaml import YamlError, load_yaml

SPLITS = ("dev", "test")
# The suites of this checkout: load_suite("v1") is benchmarks/v1.yaml.
BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
# Where generated piles are written unless a cache folder is given (relative to the working
# directory).
DEFAULT_CACHE = Path("build") / "suites"


class SuiteError(ValueError):
    """A suite that cannot be used; the message is one line naming the file and the field."""


@dataclass
class GeneratedPiles:
    # The folder the piles are written to, under the suite's cache folder (default
    # <layout>_<seed>).
    name: str = ""
    # evaluation/pile_layouts.LAYOUTS: random (dropped from above) or a packed layout.
    layout: str = "random"
    seed: int = 0
    # Piles first .. first + count - 1 of the seed (pile k draws from default_rng([seed, k])).
    first: int = 0
    count: int = 1
    # Bags per pile, inclusive, and each bag's length, width and thickness ranges (m).
    bags: list[int] = field(default_factory=lambda: [6, 12])
    length: list[float] = field(default_factory=lambda: [0.11, 0.17])
    width: list[float] = field(default_factory=lambda: [0.065, 0.09])
    thickness: list[float] = field(default_factory=lambda: [0.03, 0.045])
    trials: str = "0"


@dataclass
class CommittedScenarios:
    # Scenario files, relative to the suite file.
    files: list[str] = field(default_factory=list)
    trials: str = "0"


@dataclass
class Split:
    generated: list[GeneratedPiles] = field(default_factory=list)
    scenarios: list[CommittedScenarios] = field(default_factory=list)


@dataclass
class SuiteSpec:
    name: str = ""
    description: str = ""
    dev: Split = field(default_factory=Split)
    test: Split = field(default_factory=Split)


@dataclass(frozen=True)
class Pile:
    """One scenario file of a split and the trials it runs."""

    # The file's name without .yaml (pile_<k> of a generated group, a committed file's stem).
    stem: str
    # Its place in the suite file, e.g. "test.generated[0]".
    source: str
    text: str
    trials: tuple
    # A committed file's path; a generated pile's is where Suite.scenarios writes it.
    path: Path | None = None
    # A generated pile's group folder name and make_piles' "_about" of it.
    group: str = ""
    about: dict = field(default_factory=dict, hash=False, compare=False)
    # What else the file's content depends on: (name, bytes) of object specs and meshes.
    depends: tuple = ()


def _trials(text: str, where: str) -> tuple:
    """Trial numbers of a suite's `trials` ("100-109", "0", "0-4,100-109")."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        return tuple(parse_trials(",".join(p if "-" in p else f"{p}-{p}" for p in parts)))
    except ValueError as e:
        raise SuiteError(
            f"field '{where}' {e}; allowed: trials such as 0, 100-109 or 0-4,100-109"
        ) from None


def _range(value: list, where: str, integer: bool) -> tuple:
    ok = len(value) == 2 and 0 < value[0] <= value[1]
    if not ok:
        kind = "bag counts" if integer else "metres"
        raise SuiteError(f"field '{where}' is {value!r}; allowed: [LO, HI] of {kind}, 0 < LO <= HI")
    return (int(value[0]), int(value[1])) if integer else (float(value[0]), float(value[1]))


def _check(spec: SuiteSpec) -> None:
    if not spec.name:
        raise SuiteError("field 'name' is empty; allowed: the suite's name, e.g. v1")
    for split in SPLITS:
        s = getattr(spec, split)
        names = set()
        for i, g in enumerate(s.generated):
            where = f"{split}.generated[{i}]"
            if g.layout not in pile_layouts.LAYOUTS:
                raise SuiteError(
                    f"field '{where}.layout' is {g.layout!r}; allowed values: "
                    + ", ".join(pile_layouts.LAYOUTS)
                )
            for key, low in (("seed", 0), ("first", 0), ("count", 1)):
                if getattr(g, key) < low:
                    raise SuiteError(
                        f"field '{where}.{key}' is {getattr(g, key)}; allowed: an integer >= {low}"
                    )
            _range(g.bags, f"{where}.bags", True)
            for dim in ("length", "width", "thickness"):
                _range(getattr(g, dim), f"{where}.{dim}", False)
            _trials(g.trials, f"{where}.trials")
            name = g.name or f"{g.layout}_{g.seed}"
            if not name.replace("_", "").replace("-", "").isalnum():
                raise SuiteError(
                    f"field '{where}.name' is {g.name!r}; allowed: letters, digits, _ and -"
                )
            if name in names:
                raise SuiteError(f"field '{where}.name': {name!r} names two groups of {split}")
            names.add(name)
        for i, c in enumerate(s.scenarios):
            _trials(c.trials, f"{split}.scenarios[{i}].trials")
            if not c.files:
                raise SuiteError(f"field '{split}.scenarios[{i}].files' is empty")


def _numbers_as_text(raw):
    """The raw suite with a `trials` given as a bare number (`trials: 0`) read as its text."""
    if not isinstance(raw, dict):
        return raw
    for split in SPLITS:
        groups = raw.get(split)
        if not isinstance(groups, dict):
            continue
        for key in ("generated", "scenarios"):
            items = groups.get(key)
            for g in items if isinstance(items, list) else []:
                t = g.get("trials") if isinstance(g, dict) else None
                if isinstance(t, int) and not isinstance(t, bool):
                    g["trials"] = str(t)
    return raw


def spec_from_text(text: str, filename: str = "<string>") -> SuiteSpec:
    """The checked SuiteSpec of a suite file's text; raises SuiteError ('<filename>: ...')."""
    try:
        raw = _numbers_as_text(load_yaml(text) or {})
        check_raw(raw, SuiteSpec, "")
        data = yaml.safe_dump(promote_ints(raw, SuiteSpec), sort_keys=False)
        spec = yaml_load_typed(schema=SuiteSpec, data=data, allow_schema_with_no_yaml=True)
        _check(spec)
    except (YamlError, ScenarioError, SuiteError) as e:
        raise SuiteError(f"{filename}: {e}") from None
    except RuntimeError as e:  # yaml_load_typed's own complaint, should the checks miss one
        raise SuiteError(f"{filename}: {str(e).splitlines()[0]}") from None
    return spec


def _pile_spec(g: GeneratedPiles):
    from pile_retrieval.diagrams.scenario import Scenario
    from pile_retrieval.diagrams.scenario_checks import widest_graspable
    from pile_retrieval.evaluation.piles import PileSpec

    return PileSpec(
        bags=_range(g.bags, "bags", True),
        length=_range(g.length, "length", False),
        width=_range(g.width, "width", False),
        thickness=_range(g.thickness, "thickness", False),
        max_width=widest_graspable(Scenario()),  # as make_piles caps them
    )


def _check_spec(spec, filename: str, where: str) -> None:
    """Raises SuiteError when a generated group's ranges would draw piles that a scenario file
    may not hold, or more bags than the pile area and the camera take (piles.check_spec, the
    check make_piles makes)."""
    from pile_retrieval.diagrams.scenario import Scenario
    from pile_retrieval.evaluation.piles import check_spec
    from pile_retrieval.systems.checks import ConfigError

    try:
        check_spec(spec, Scenario().camera)
    except ConfigError as e:
        raise SuiteError(f"{filename}: {e.within(where)}") from None


def _depends(path: Path, text: str) -> tuple:
    """(name, bytes) of the files a committed scenario's objects name: specs, demonstrations,
    and each spec's mesh."""
    from pile_retrieval.diagrams.scenario import resolve_object_paths

    try:
        raw = load_yaml(text)
    except YamlError:
        return ()
    out = []
    for o in (resolve_object_paths(raw, str(path)) or {}).get("objects") or []:
        for key in ("spec", "demonstrations"):
            f = Path(o.get(key) or "") if isinstance(o, dict) else Path()
            if f.is_file():
                out.append((f.name, f.read_bytes()))
                if key == "spec":
                    mesh = (load_yaml(f.read_text()) or {}).get("mesh")
                    if isinstance(mesh, str) and (f.parent / mesh).is_file():
                        out.append((mesh, (f.parent / mesh).read_bytes()))
    return tuple(out)


class Suite:
    """A loaded suite: its spec, its piles per split, its hash (see the module docstring)."""

    def __init__(self, spec: SuiteSpec, path: Path, cache_dir=None):
        self.spec = spec
        self.path = Path(path)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else DEFAULT_CACHE
        self._piles: dict = {}
        self._hash: str | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    def piles(self, split: str) -> list:
        """The Piles of a split, in the suite file's order (generated piles made in memory)."""
        if split not in SPLITS:
            raise SuiteError(f"split {split!r}; allowed values: {', '.join(SPLITS)}")
        if split not in self._piles:
            self._piles[split] = self._make_piles(split)
        return self._piles[split]

    def _make_piles(self, split: str) -> list:
        s = getattr(self.spec, split)
        out = []
        for i, g in enumerate(s.generated):
            where = f"{split}.generated[{i}]"
            trials, spec = _trials(g.trials, f"{where}.trials"), _pile_spec(g)
            _check_spec(spec, f"{self.path}", where)
            for k in range(g.first, g.first + g.count):
                raw, header = pile_layouts.pile_file(g.seed, k, spec, g.layout)
                text = pile_layouts.pile_text(raw, header)
                name = g.name or f"{g.layout}_{g.seed}"
                out.append(Pile(f"pile_{k:03d}", where, text, trials, None, name, raw["_about"]))
        for i, c in enumerate(s.scenarios):
            where = f"{split}.scenarios[{i}]"
            trials = _trials(c.trials, f"{where}.trials")
            for j, f in enumerate(c.files):
                path = (self.path.parent / f).resolve()
                try:
                    text = path.read_text(encoding="utf-8")
                except (OSError, UnicodeDecodeError) as e:
                    raise SuiteError(
                        f"{self.path}: field '{where}.files[{j}]' is {f!r}: cannot read "
                        f"{path} ({getattr(e, 'strerror', None) or type(e).__name__})"
                    ) from None
                out.append(Pile(path.stem, where, text, trials, path, depends=_depends(path, text)))
        return out

    def content_hash(self) -> str:
        """sha256 (hex) over the canonical suite and every pile's content, split by split."""
        if self._hash is None:
            h = hashlib.sha256()
            h.update(json.dumps(dataclasses.asdict(self.spec), sort_keys=True).encode())
            for split in SPLITS:
                for p in self.piles(split):
                    h.update(f"\0{split}\0{p.group}/{p.stem}\0{p.trials}\0".encode())
                    h.update(hashlib.sha256(p.text.encode()).digest())
                    for name, data in p.depends:
                        h.update(f"\0{name}\0".encode() + hashlib.sha256(data).digest())
            self._hash = h.hexdigest()
        return self._hash

    def materialise(self, split: str) -> list:
        """The split's Piles with their paths, the generated ones written into the cache
        folder (rewritten only when their content differs)."""
        out: list = []
        rows: dict = {}  # folder -> its piles.json rows
        for p in self.piles(split):
            if p.path is None:
                folder = self.cache_dir / self.name / p.group
                folder.mkdir(parents=True, exist_ok=True)
                path = folder / f"{p.stem}.yaml"
                if not path.is_file() or path.read_text() != p.text:
                    path.write_text(p.text)
                rows.setdefault(folder, []).append({"file": path.name, **p.about})
                p = dataclasses.replace(p, path=path)
            out.append(p)
        for folder, r in rows.items():  # what evaluation/report.pile_info reads
            text = piles_json_text(r)
            index = folder / "piles.json"
            if not index.is_file() or index.read_text() != text:
                index.write_text(text)
        return out

    def scenarios(self, split: str) -> list:
        """[(scenario file, trial)] of a split, generated piles written first."""
        return [(p.path, t) for p in self.materialise(split) for t in p.trials]

    def jobs(self, split: str, planners) -> list:
        """The sweep's Jobs of a split: every (scenario file, trial) with every planner."""
        return [
            Job(str(path), planner, trial)
            for path, trial in self.scenarios(split)
            for planner in planners
        ]

    def check_disjoint(self) -> None:
        """Raises SuiteError when a (scenario content, trial) is in both splits."""
        seen = {}
        for p in self.piles("dev"):
            for t in p.trials:
                seen[(p.text, t)] = p
        for p in self.piles("test"):
            for t in p.trials:
                if (p.text, t) in seen:
                    d = seen[(p.text, t)]
                    raise SuiteError(
                        f"{self.path}: fields '{d.source}' and '{p.source}': the pile "
                        f"{p.group or p.stem}/{p.stem} trial {t} is in both dev and test"
                    )


def suite_path(name_or_path) -> Path:
    """benchmarks/<name>.yaml for a bare name, else the path as given."""
    text = str(name_or_path)
    if "/" not in text and not text.endswith((".yaml", ".yml")):
        return BENCHMARKS / f"{text}.yaml"
    return Path(text)


def load_suite(name_or_path, cache_dir=None) -> Suite:
    """The checked Suite of a suite name (benchmarks/<name>.yaml) or file; SuiteError if it
    cannot be read or used, or its splits share a pile and trial."""
    path = suite_path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        known = sorted(p.stem for p in BENCHMARKS.glob("*.yaml"))
        raise SuiteError(
            f"{path}: cannot read the suite file "
            f"({getattr(e, 'strerror', None) or type(e).__name__}); suites here: "
            + ", ".join(known)
        ) from None
    suite = Suite(spec_from_text(text, str(path)), path, cache_dir)
    suite.check_disjoint()
    return suite


def split_scenarios(name_or_path, split: str, cache_dir=None) -> list:
    """[(scenario file, trial)] of a suite's split (load_suite(...).scenarios(split))."""
    return load_suite(name_or_path, cache_dir).scenarios(split)


def code_version() -> str:
    """The package's version, with `git describe --always --dirty` of the checkout it runs
    from when there is one ("0.1.0+e4c64e5-dirty")."""
    from importlib import metadata

    try:
        version = metadata.version("pile-retrieval")
    except metadata.PackageNotFoundError:
        version = "unknown"
    try:
        described = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return version
    tag = described.stdout.strip()
    return f"{version}+{tag}" if described.returncode == 0 and tag else version
