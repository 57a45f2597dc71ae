"""The sweep spec: a TOML file that says which runs a sweep makes and what it keeps.

::

    model = "rengifo2010"            # built-in name or model file (relative to the spec's folder)
    name = "m3 strength"             # optional label, kept in the store

    [run]                            # base keyword arguments of nmsim.simulate
    criterion = 21                   # also: alpha, tm, duration, kp, kd, kf, inner_loop,
    duration = 5.0                   #       control_rate, substeps

    [sample]
    method = "grid"                  # "grid" | "random" | "sobol" | "saltelli"
    n = 1000                         # random / sobol: points; saltelli: base sample N
    seed = 1                         # random / sobol / saltelli (default 0)
    second_order = false             # saltelli: also second-order indices (n * (2d + 2) points)

    [parameters]                     # grid: lists of values; random / sobol / saltelli: [low, high]
    alpha = [0.2, 0.3, 0.4]
    "muscles.m3_elbow_flexor.fo" = [800.0, 900.0, 1000.0]

    [cross]                          # optional: every point above runs once per combination of these
    criterion = [21, 27]

    [output]
    keep = "summary"                 # or "traces"
    save_rate = 100                  # Hz, traces (a divisor of the control rate)
    summary_rate = 1000              # Hz the summaries are computed at (default: the control rate)
    variables = ["q", "q_des"]       # traces: which per-tick variables (default: all)
    max_windows = 4                  # envelope windows kept per muscle and run

Parameter keys are dotted paths (:mod:`nmsim.sweep.paths`): run settings
(``alpha``, ``kp``, ``kp.elbow``, ``criterion`` ...) or fields of the model file
(``muscles.m3_elbow_flexor.fo``, ``muscles.*.Kt``, ``moment_arms.1.2``,
``angle_reference``). A parameter's value may also be a table:

- ``{ values = [...] }`` (grid, ``[cross]``);
- ``{ low = 0.02, high = 0.035 }`` uniform, ``log = true`` log-uniform;
- ``{ mean = 900.0, sd = 50.0 }`` normal, truncated to ``low``/``high`` if given;
- ``{ choices = ["hanging", "horizontal"] }`` one of these, equally likely;
- ``set = ["path", ...]`` puts the value in several places, and
  ``set = { "path" = factor, ... }`` puts ``factor * value`` there: then the key
  is a free name, e.g. the paper's shared moment arm ``ra`` with
  ``set = { "moment_arms.shoulder.m1_shoulder_flexor" = 1.0,
  "moment_arms.shoulder.m2_shoulder_extensor" = -1.0, ... }``.

``alpha`` applies to criterion (21) only: runs of another criterion (in a
``[cross]`` over criteria, say) leave it out.

Everything is checked by :func:`load_spec` before a run starts, and every
problem is one line naming the spec key (:class:`SpecError`): unknown keys, a
path that matches nothing, a value outside its field's valid range (found by
building the model, and the run's settings, for each grid value, for each
bound, and for the corners of the box of bounds).

>>> spec = spec_from_text('''
... model = "rengifo2010"
... [run]
... criterion = 21
... duration = 0.1
... [parameters]
... alpha = [0.2, 0.4]
... "muscles.m3_elbow_flexor.fo" = [800.0, 900.0, 1000.0]
... ''')
>>> spec.n_runs, spec.method, [p.name for p in spec.parameters]
(6, 'grid', ['alpha', 'muscles.m3_elbow_flexor.fo'])
>>> spec.run_options(5)
({'criterion': 21, 'alpha': 0.4}, [(('muscles', 2, 'fo'), 1000.0)])
>>> spec_from_text('model = "rengifo2010"\\n[run]\\ncriterion = 21\\n[parameters]\\n"muscles.m3.fo" = [1.0]')
Traceback (most recent call last):
...
nmsim.sweep.spec.SpecError: <spec>: parameters."muscles.m3.fo": 'muscles' has no item named 'm3' ...
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nmsim.errors import NmsimError
from nmsim.sweep import sampling
from nmsim.sweep.paths import PER_JOINT_KEYS, RUN_KEYS, SHARED_KEYS, PathError, Target, resolve

__all__ = ["KEEP", "SpecError", "OutputSpec", "Parameter", "SweepSpec", "load_spec", "spec_from_text"]

#: Top-level keys of a spec.
SPEC_KEYS = ("model", "name", "run", "sample", "parameters", "cross", "output")
SAMPLE_KEYS = ("method", "n", "seed", "second_order")
OUTPUT_KEYS = ("keep", "save_rate", "summary_rate", "variables", "max_windows")
PARAM_KEYS = ("values", "low", "high", "log", "mean", "sd", "choices", "set")
#: What a sweep keeps per run: summary metrics only, or also decimated traces.
KEEP = ("summary", "traces")
#: Envelope windows kept per muscle and run (more are counted, not stored).
DEFAULT_MAX_WINDOWS = 4
#: Corners of the box of bounds checked before a sweep starts; beyond this many a
#: seeded random subset of them (every single bound is always checked).
MAX_CORNER_CHECKS = 512
#: Names a parameter may not take: dimensions and variables of the store.
RESERVED_NAMES = ("run", "point", "joint", "muscle", "time", "window", "bound", "chunk")


class SpecError(NmsimError, ValueError):
    """A sweep spec is malformed; the message is one line naming the file and the key."""


def _fmt_key(key: str) -> str:
    return key if key.replace("_", "").isalnum() else json.dumps(key)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _is_scalar(x) -> bool:
    return isinstance(x, (int, float, str)) and not isinstance(x, bool)


def _unknown(where: str, key: str, allowed) -> str:
    import difflib

    close = difflib.get_close_matches(key, list(allowed), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else f" (allowed: {', '.join(allowed)})"
    return f"{where}: unknown key {key!r}{hint}"


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Parameter:
    """One swept quantity: its coordinate ``name`` (the spec key), where its value
    goes (``targets``: pairs of :class:`~nmsim.sweep.paths.Target` and a factor,
    ``None`` to copy the value as is) and how it is drawn (``dist``):
    ``"values"`` (a grid axis), ``"uniform"``, ``"loguniform"``, ``"normal"``
    (truncated to ``low``/``high`` when finite) or ``"choices"``."""

    name: str
    targets: tuple
    dist: str
    values: tuple = ()
    low: float = -math.inf
    high: float = math.inf
    mean: float = math.nan
    sd: float = math.nan

    @property
    def discrete(self) -> bool:
        """Drawn from a list (design entries are indices into ``values``)."""
        return self.dist in ("values", "choices")

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map points ``u`` in [0, 1) through this parameter's inverse CDF: indices
        into ``values`` for a discrete parameter, floats otherwise."""
        u = np.asarray(u, dtype=float)
        if self.discrete:
            k = len(self.values)
            return np.minimum((u * k).astype(np.int64), k - 1)
        if self.dist == "uniform":
            return self.low + u * (self.high - self.low)
        if self.dist == "loguniform":
            lo, hi = math.log(self.low), math.log(self.high)
            return np.exp(lo + u * (hi - lo))
        from scipy import stats

        u = np.clip(u, 1e-12, 1.0 - 1e-12)
        if math.isinf(self.low) and math.isinf(self.high):
            return stats.norm.ppf(u, loc=self.mean, scale=self.sd)
        a, b = (self.low - self.mean) / self.sd, (self.high - self.mean) / self.sd
        return stats.truncnorm.ppf(u, a, b, loc=self.mean, scale=self.sd)

    def value(self, entry):
        """The Python value of one design entry (an index or a float)."""
        if self.discrete:
            return self.values[int(entry)]
        return float(entry)

    def describe(self) -> dict:
        d = {"name": self.name, "dist": self.dist,
             "targets": {t.label: f for t, f in self.targets}}
        if self.discrete:
            d["values"] = list(self.values)
        for k in ("low", "high", "mean", "sd"):
            v = getattr(self, k)
            if math.isfinite(v):
                d[k] = v
        return d


def _parse_targets(where, key, table, model_dict, joint_names):
    """The targets of a parameter (pairs of target and factor): its ``set``, or its key as the path."""
    sets = table.get("set") if isinstance(table, dict) else None
    if sets is None:
        paths = {key: None}
    elif isinstance(sets, list) and sets and all(isinstance(p, str) for p in sets):
        paths = {p: None for p in sets}
    elif isinstance(sets, dict) and sets and all(_is_number(f) for f in sets.values()):
        paths = {p: float(f) for p, f in sets.items()}
    else:
        raise SpecError(f"{where}: set must be a list of paths or a table of path = factor, got {sets!r}")
    targets = []
    for path, factor in paths.items():
        try:
            found = resolve(path, model_dict, joint_names)
        except PathError as exc:
            inner = "" if sets is None else f"set {json.dumps(path)}: "
            raise SpecError(f"{where}: {inner}{exc}") from None
        targets.extend((t, factor) for t in found)
    return tuple(targets)


def _parse_parameter(where, key, raw, method, model_dict, joint_names, *, grid) -> Parameter:
    if not isinstance(key, str) or not key.strip():
        raise SpecError(f"{where}: a parameter needs a non-empty name")
    if key in RESERVED_NAMES:
        raise SpecError(f"{where}: {key!r} is reserved for a dimension of the store; "
                        f"name the parameter otherwise and give its path in set = [...]")
    table = raw if isinstance(raw, dict) else None
    if table is not None:
        for k in table:
            if k not in PARAM_KEYS:
                raise SpecError(_unknown(where, k, PARAM_KEYS))
    targets = _parse_targets(where, key, table, model_dict, joint_names)
    if table is None and not isinstance(raw, list):
        what = "a list of values" if grid else "[low, high] or a table such as { low = ..., high = ... }"
        raise SpecError(f"{where}: must be {what}, got {raw!r}")

    def numbers(*names):
        for n in names:
            if not _is_number(table.get(n)):
                raise SpecError(f"{where}: {n} must be a finite number, got {table.get(n)!r}")

    def choice_list(values, label):
        if not isinstance(values, list) or not values or not all(_is_scalar(v) for v in values):
            raise SpecError(f"{where}: {label} must be a non-empty list of numbers or strings, got {values!r}")
        if len({json.dumps(v) for v in values}) != len(values):
            raise SpecError(f"{where}: {label} has a repeated value: {values!r}")
        return tuple(values)

    if grid:
        values = raw if table is None else table.get("values")
        if table is not None and set(table) - {"values", "set"}:
            extra = sorted(set(table) - {"values", "set"})[0]
            raise SpecError(f"{where}: {extra!r} applies to random methods; a grid (and [cross]) "
                            f"takes {{ values = [...] }}")
        p = Parameter(key, targets, "values", values=choice_list(values, "values"))
    elif table is None:
        if len(raw) != 2 or not all(_is_number(v) for v in raw):
            raise SpecError(f"{where}: method {method!r} takes [low, high] (two numbers), got {raw!r}; "
                            f"for a list of values use {{ choices = [...] }}")
        table = {"low": raw[0], "high": raw[1]}
        p = None
    else:
        p = None
    if p is None:
        if "choices" in table:
            if set(table) - {"choices", "set"}:
                raise SpecError(f"{where}: choices takes no bounds or distribution keys")
            p = Parameter(key, targets, "choices", values=choice_list(table["choices"], "choices"))
        elif "mean" in table or "sd" in table:
            numbers("mean", "sd")
            if table["sd"] <= 0:
                raise SpecError(f"{where}: sd must be > 0, got {table['sd']!r}")
            if "log" in table:
                raise SpecError(f"{where}: log applies to {{ low, high }} only, not to a normal")
            lo, hi = table.get("low", -math.inf), table.get("high", math.inf)
            for n, v in (("low", lo), ("high", hi)):
                if n in table and not _is_number(v):
                    raise SpecError(f"{where}: {n} must be a finite number, got {v!r}")
            if not lo < hi:
                raise SpecError(f"{where}: low must be < high, got low = {lo!r}, high = {hi!r}")
            p = Parameter(key, targets, "normal", low=float(lo), high=float(hi),
                          mean=float(table["mean"]), sd=float(table["sd"]))
        elif "low" in table or "high" in table:
            numbers("low", "high")
            lo, hi = float(table["low"]), float(table["high"])
            if not lo < hi:
                raise SpecError(f"{where}: low must be < high, got [{table['low']!r}, {table['high']!r}]")
            log = table.get("log", False)
            if not isinstance(log, bool):
                raise SpecError(f"{where}: log must be true or false, got {log!r}")
            if log and lo <= 0:
                raise SpecError(f"{where}: log = true needs low > 0, got {lo!r}")
            p = Parameter(key, targets, "loguniform" if log else "uniform", low=lo, high=hi)
        else:
            raise SpecError(f"{where}: give [low, high], {{ low, high }}, {{ mean, sd }} or {{ choices }}")
    if any(isinstance(v, str) for v in p.values) and any(f is not None for _, f in targets):
        raise SpecError(f"{where}: a factor in set = {{...}} needs numeric values; use set = [paths] for text")
    return p


# --------------------------------------------------------------------------- output
@dataclass(frozen=True)
class OutputSpec:
    """What a sweep keeps: ``keep`` (``"summary"`` or ``"traces"``), the
    decimation ``summary_every`` (control ticks between the ticks summaries are
    computed on) and ``trace_every`` (between kept trace ticks), the trace
    ``variables`` and ``max_windows`` envelope windows per muscle and run."""

    keep: str = "summary"
    summary_every: int = 1
    trace_every: int = 10
    variables: tuple = ()
    max_windows: int = DEFAULT_MAX_WINDOWS


def _every(where, name, rate, control_rate) -> int:
    if not _is_number(rate) or rate <= 0:
        raise SpecError(f"{where}: {name} must be a number of Hz > 0, got {rate!r}")
    k = control_rate / rate
    if abs(k - round(k)) > 1e-9 * k or round(k) < 1:
        raise SpecError(f"{where}: {name} = {rate!r} Hz must divide the control rate "
                        f"({control_rate:g} Hz) a whole number of times")
    return int(round(k))


def _parse_output(origin, raw, control_rate, trace_names) -> OutputSpec:
    where = f"{origin}: output"
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: must be a table")
    for k in raw:
        if k not in OUTPUT_KEYS:
            raise SpecError(_unknown(where, k, OUTPUT_KEYS))
    keep = raw.get("keep", "summary")
    if keep not in KEEP:
        raise SpecError(f"{where}.keep: must be one of {', '.join(map(repr, KEEP))}, got {keep!r}")
    summary_every = _every(f"{where}.summary_rate", "summary_rate", raw.get("summary_rate", control_rate),
                           control_rate)
    trace_every, variables = summary_every, ()
    if keep == "traces":
        trace_every = _every(f"{where}.save_rate", "save_rate", raw.get("save_rate", 100.0), control_rate)
        if trace_every % summary_every:
            raise SpecError(f"{where}: save_rate must be summary_rate divided by a whole number "
                            f"(traces are every n-th tick of the summary grid)")
        variables = raw.get("variables", list(trace_names))
        if (not isinstance(variables, list) or not variables
                or not all(isinstance(v, str) for v in variables)):
            raise SpecError(f"{where}.variables: must be a non-empty list of names, got {variables!r}")
        for v in variables:
            if v not in trace_names:
                raise SpecError(_unknown(f"{where}.variables", v, trace_names).replace("unknown key",
                                                                                     "unknown variable"))
        variables = tuple(dict.fromkeys(variables))
    else:
        for k in ("save_rate", "variables"):
            if k in raw:
                raise SpecError(f"{where}.{k}: applies to keep = \"traces\" only")
    mw = raw.get("max_windows", DEFAULT_MAX_WINDOWS)
    if isinstance(mw, bool) or not isinstance(mw, int) or mw < 1:
        raise SpecError(f"{where}.max_windows: must be an integer >= 1, got {mw!r}")
    return OutputSpec(keep=keep, summary_every=summary_every, trace_every=trace_every,
                      variables=variables, max_windows=mw)


# --------------------------------------------------------------------------- the spec
@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep spec and its design (one entry per run and parameter).

    ``run_options(i)`` gives run ``i``'s keyword arguments (of
    :func:`nmsim.simulate`, less ``duration`` and ``control_rate``, which are
    in ``common``) and its model changes (pairs of keys into the parsed model
    file and value); ``coordinate(name)`` the values of one parameter over all
    runs. Runs are ordered point by point, the ``[cross]`` combinations of each
    point innermost."""

    text: str
    origin: str
    model: object
    model_ref: str
    model_dict: dict
    run: dict
    common: dict
    method: str
    n: int
    seed: int
    second_order: bool
    parameters: tuple
    cross: tuple
    output: OutputSpec
    n_points: int
    design: dict = field(repr=False)
    default_gains: dict = field(repr=False, default_factory=dict)
    name: str = ""

    @property
    def n_runs(self) -> int:
        return self.n_points * self.n_cross

    @property
    def n_cross(self) -> int:
        return int(np.prod([len(c.values) for c in self.cross])) if self.cross else 1

    @property
    def all_parameters(self) -> tuple:
        return self.parameters + self.cross

    @property
    def duration(self) -> float:
        return float(self.common.get("duration", 5.0))

    def point_of(self, i: int) -> int:
        return int(i) // self.n_cross

    def assignment(self, i: int) -> list:
        """``[(Parameter, value), ...]`` of run ``i``."""
        return [(p, p.value(self.design[p.name][i])) for p in self.all_parameters]

    def run_options(self, i: int):
        """``(run keyword arguments, model changes)`` of run ``i``."""
        return self.compose(self.assignment(i))

    def compose(self, assignment):
        """Run options for ``[(Parameter, value), ...]``, the others at their base."""
        run = dict(self.run)
        changes = []
        for p, v in assignment:
            for t, factor in p.targets:
                val = v if factor is None else float(v) * factor
                if t.kind == "model":
                    changes.append((t.keys, val))
                elif len(t.keys) == 1:
                    run[t.keys[0]] = val
                else:
                    k, j = t.keys
                    n_j = len(self.default_gains[k])
                    gains = list(np.broadcast_to(np.asarray(run.get(k, self.default_gains[k]), dtype=float),
                                                 (n_j,)))
                    gains[j] = float(val)
                    run[k] = [float(g) for g in gains]
        if "alpha" in run and not _is_criterion_21(run.get("criterion")):
            run.pop("alpha")
        return run, changes

    def coordinate(self, name: str) -> np.ndarray:
        """The values of parameter ``name`` over all runs (numbers, or text)."""
        p = next(q for q in self.all_parameters if q.name == name)
        entries = self.design[name]
        if p.discrete:
            vals = p.values
            if all(isinstance(v, str) for v in vals):
                return np.asarray(vals, dtype=object)[entries]
            if all(isinstance(v, int) for v in vals):
                return np.asarray(vals, dtype=np.int64)[entries]
            return np.asarray([float(v) if not isinstance(v, str) else v for v in vals])[entries]
        return np.asarray(entries, dtype=float)

    def describe(self) -> dict:
        """The resolved spec as JSON-ready data (recorded in the store)."""
        return {"name": self.name, "model": self.model_ref, "model_path": getattr(self.model, "path", ""),
                "run": self.run, "common": self.common, "method": self.method, "n": self.n,
                "seed": self.seed, "second_order": self.second_order, "n_points": self.n_points,
                "n_runs": self.n_runs, "parameters": [p.describe() for p in self.parameters],
                "cross": [c.describe() for c in self.cross],
                "output": {"keep": self.output.keep, "summary_every": self.output.summary_every,
                           "trace_every": self.output.trace_every, "variables": list(self.output.variables),
                           "max_windows": self.output.max_windows}}

    def sha256(self) -> str:
        """Identity of the sweep: the resolved spec and the model text (not comments
        or layout of the spec file). A store is resumed only by the same sweep."""
        described = {k: v for k, v in self.describe().items() if k != "model_path"}   # where it was read: not identity
        payload = json.dumps({"spec": described, "model": self.model.source}, sort_keys=True, default=str)
        return hashlib.sha256(payload.encode()).hexdigest()


def _is_criterion_21(criterion) -> bool:
    """True if ``criterion`` names (21), the only criterion with an ``alpha``."""
    from nmsim.control.force_sharing.criteria import get_criterion

    try:
        return get_criterion(criterion).equation == "21"
    except (TypeError, ValueError):
        return False


def _load_model(origin, ref, base_dir):
    from nmsim.models import Model, load_model

    if isinstance(ref, Model):
        return ref, ref.path or ref.name
    if not isinstance(ref, (str, os.PathLike)) or not os.fspath(ref).strip():
        raise SpecError(f"{origin}: model must be a built-in model name or a model file, got {ref!r}")
    ref = os.fspath(ref)
    candidate = ref
    if base_dir is not None and not os.path.isabs(ref) and (Path(base_dir) / ref).is_file():
        candidate = str(Path(base_dir) / ref)
    try:
        return load_model(candidate), ref
    except (NmsimError, ValueError, TypeError, OSError) as exc:
        raise SpecError(f"{origin}: model: {' '.join(str(exc).split())}") from None


def spec_from_text(text: str, origin: str = "<spec>", *, base_dir=None) -> SweepSpec:
    """A :class:`SweepSpec` from the TOML text of a spec (see the module docstring);
    ``origin`` names it in messages, ``base_dir`` is where a relative model path is
    looked for first."""
    if not isinstance(text, str):
        raise TypeError(f"spec_from_text(): text must be a str, got {type(text).__name__}")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{origin}: not valid TOML: {' '.join(str(exc).split())}") from None
    return _build(raw, text, origin, base_dir)


def load_spec(source, *, base_dir=None) -> SweepSpec:
    """A :class:`SweepSpec` from a spec file (path), a dict of the same form, or a
    ``SweepSpec`` (returned as is).

    >>> load_spec({"model": "rengifo2010", "run": {"criterion": 27, "duration": 0.1},
    ...            "parameters": {"tm": [2.0, 3.0]}}).n_runs
    2
    """
    if isinstance(source, SweepSpec):
        return source
    if isinstance(source, dict):
        import tomli_w

        clean = {k: v for k, v in source.items() if not (k == "model" and not isinstance(v, str))}
        try:
            text = tomli_w.dumps(clean)
        except TypeError as exc:
            raise SpecError(f"<dict>: cannot be written as TOML: {exc}") from None
        return _build(dict(source), text, "<dict>", base_dir)
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(f"load_spec(): source must be a spec file path, a dict or a SweepSpec, "
                        f"got {type(source).__name__}")
    path = Path(source)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{os.fspath(source)}: no such file") from None
    except IsADirectoryError:
        raise SpecError(f"{os.fspath(source)}: is a directory, not a spec file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{os.fspath(source)}: cannot read: {exc}") from None
    return spec_from_text(text, origin=os.fspath(source), base_dir=path.parent if base_dir is None else base_dir)


def _build(raw: dict, text: str, origin: str, base_dir) -> SweepSpec:
    from nmsim.simulation.settings import make_settings

    for k in raw:
        if k not in SPEC_KEYS:
            raise SpecError(_unknown(origin, k, SPEC_KEYS))
    if "model" not in raw:
        raise SpecError(f"{origin}: missing key 'model' (a built-in model name or a model file)")
    model, model_ref = _load_model(origin, raw["model"], base_dir)
    try:
        model_dict = tomllib.loads(model.source)
    except (tomllib.TOMLDecodeError, TypeError) as exc:
        raise SpecError(f"{origin}: model: its text is not TOML ({exc})") from None
    joint_names = tuple(model.joint_names)
    name = raw.get("name", "")
    if not isinstance(name, str):
        raise SpecError(f"{origin}: name must be a string, got {name!r}")

    # ---- [run]
    run_raw = raw.get("run", {})
    if not isinstance(run_raw, dict):
        raise SpecError(f"{origin}: run must be a table of nmsim.simulate options")
    allowed_run = RUN_KEYS + SHARED_KEYS
    for k in run_raw:
        if k not in allowed_run:
            msg = _unknown(f"{origin}: run", k, allowed_run)
            if k in ("save_every", "backend", "progress", "trajectory", "model"):
                msg = (f"{origin}: run: {k!r} is not a sweep setting (output rates are in [output], "
                       f"the model at the top)")
            raise SpecError(msg)
    run = {k: v for k, v in run_raw.items() if k in RUN_KEYS}
    common = {k: v for k, v in run_raw.items() if k in SHARED_KEYS}
    control_rate = float(common.get("control_rate", 1000.0)) if _is_number(common.get("control_rate", 1000.0)) \
        else None
    if control_rate is None or control_rate <= 0:
        raise SpecError(f"{origin}: run.control_rate: must be a number of Hz > 0, got {common['control_rate']!r}")

    # ---- [sample]
    sample = raw.get("sample", {})
    if not isinstance(sample, dict):
        raise SpecError(f"{origin}: sample must be a table")
    for k in sample:
        if k not in SAMPLE_KEYS:
            raise SpecError(_unknown(f"{origin}: sample", k, SAMPLE_KEYS))
    method = sample.get("method", "grid")
    if method not in sampling.METHODS:
        raise SpecError(f"{origin}: sample.method: must be one of "
                        f"{', '.join(map(repr, sampling.METHODS))}, got {method!r}")
    grid = method == "grid"
    n, seed, second_order = 0, 0, False
    if grid:
        for k in ("n", "seed", "second_order"):
            if k in sample:
                raise SpecError(f"{origin}: sample.{k}: does not apply to method \"grid\" "
                                f"(its size is the product of the value lists)")
    else:
        n = sample.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise SpecError(f"{origin}: sample.n: method {method!r} needs n, an integer >= 1, got {n!r}")
        seed = sample.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SpecError(f"{origin}: sample.seed: must be an integer >= 0, got {seed!r}")
        second_order = sample.get("second_order", False)
        if not isinstance(second_order, bool):
            raise SpecError(f"{origin}: sample.second_order: must be true or false, got {second_order!r}")
        if second_order and method != "saltelli":
            raise SpecError(f"{origin}: sample.second_order: applies to method \"saltelli\" only")

    # ---- [parameters] and [cross]
    params_raw = raw.get("parameters", {})
    cross_raw = raw.get("cross", {})
    for label, tbl in (("parameters", params_raw), ("cross", cross_raw)):
        if not isinstance(tbl, dict):
            raise SpecError(f"{origin}: {label} must be a table of path = values")
    if not params_raw and not cross_raw:
        raise SpecError(f"{origin}: parameters: give at least one parameter to sweep")
    if not grid and not params_raw:
        raise SpecError(f"{origin}: parameters: method {method!r} needs at least one parameter with bounds")
    parameters = tuple(_parse_parameter(f"{origin}: parameters.{_fmt_key(k)}", k, v, method, model_dict,
                                        joint_names, grid=grid) for k, v in params_raw.items())
    cross = tuple(_parse_parameter(f"{origin}: cross.{_fmt_key(k)}", k, v, "grid", model_dict,
                                   joint_names, grid=True) for k, v in cross_raw.items())
    _check_overlaps(origin, parameters + cross, joint_names)

    # ---- criterion and alpha
    crit_params = [p for p in parameters + cross if any(t.keys == ("criterion",) for t, _ in p.targets)]
    if "criterion" not in run and not crit_params:
        raise SpecError(f"{origin}: run.criterion: missing (give it in [run], or sweep it)")
    criteria = ([v for p in crit_params for v in p.values] if crit_params else [run["criterion"]])
    alpha_params = [p for p in parameters + cross if any(t.keys == ("alpha",) for t, _ in p.targets)]
    if alpha_params and not any(_is_criterion_21(c) for c in criteria):
        raise SpecError(f"{origin}: {('parameters.' if alpha_params[0] in parameters else 'cross.')}"
                        f"{alpha_params[0].name}: alpha applies to criterion (21) only, and no run of "
                        f"this sweep uses (21)")
    try:
        base_settings = make_settings(len(joint_names), criterion=criteria[0],
                                      **{k: v for k, v in run.items() if k not in ("criterion", "alpha")},
                                      **common)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"{origin}: run: {' '.join(str(exc).split())}") from None

    # ---- [output]
    from nmsim.io.dataset import VARIABLE_META

    output = _parse_output(origin, raw.get("output"), control_rate, tuple(VARIABLE_META))

    # ---- the design
    if grid:
        idx = sampling.grid_indices([len(p.values) for p in parameters])
        columns = {p.name: idx[:, k] for k, p in enumerate(parameters)}
        n_pts = idx.shape[0]
    else:
        u = sampling.unit_sample(method, n, len(parameters), seed=seed, second_order=second_order)
        columns = {p.name: p.from_unit(u[:, k]) for k, p in enumerate(parameters)}
        n_pts = u.shape[0]
    n_cross = int(np.prod([len(c.values) for c in cross])) if cross else 1
    design = {name: np.repeat(col, n_cross) for name, col in columns.items()}
    if cross:
        cidx = sampling.grid_indices([len(c.values) for c in cross])
        for k, c in enumerate(cross):
            design[c.name] = np.tile(cidx[:, k], n_pts)

    spec = SweepSpec(text=text, origin=origin, model=model, model_ref=str(model_ref), model_dict=model_dict,
                     run=run, common=common, method=method, n=n, seed=seed, second_order=second_order,
                     parameters=parameters, cross=cross, output=output, n_points=n_pts, design=design,
                     default_gains={"kp": base_settings.kp, "kd": base_settings.kd}, name=name)
    _check_values(spec, columns)
    return spec


def _atoms(p: Parameter, n_joints: int):
    for t, _ in p.targets:
        if t.kind == "run" and t.keys[0] in PER_JOINT_KEYS:
            joints = range(n_joints) if len(t.keys) == 1 else [t.keys[1]]
            for j in joints:
                yield ("run", t.keys[0], j), t.label
        else:
            yield (t.kind,) + tuple(t.keys), t.label


def _check_overlaps(origin, params, joint_names):
    seen = {}
    for p in params:
        for atom, label in _atoms(p, len(joint_names)):
            if atom in seen and seen[atom] != p.name:
                raise SpecError(f"{origin}: parameters {seen[atom]!r} and {p.name!r} both set {label}")
            seen[atom] = p.name


# --------------------------------------------------------------------------- value checks
def _short(msg: str, origin: str) -> str:
    msg = " ".join(str(msg).split())
    head = f"{origin}: "
    return msg[len(head):] if origin and msg.startswith(head) else msg


def _check_assignment(spec: SweepSpec, assignment, cache):
    """Build the settings and model of one assignment; returns an error message or None."""
    from nmsim.models.loader import model_from_dict
    from nmsim.simulation.settings import make_settings
    from nmsim.sweep.paths import apply_model_changes

    run, changes = spec.compose(assignment)
    try:
        make_settings(spec.model.n_joints, **run, **spec.common)
    except (TypeError, ValueError) as exc:
        return " ".join(str(exc).split())
    if changes:
        key = json.dumps(changes, default=str)
        if key not in cache:
            try:
                model_from_dict(apply_model_changes(spec.model_dict, changes), origin="model")
                cache[key] = None
            except (NmsimError, ValueError, TypeError) as exc:
                cache[key] = _short(exc, "model")
        return cache[key]
    return None


def _check_values(spec: SweepSpec, columns) -> None:
    """Every value of every parameter alone, then the corners of the box of
    extremes, before any run starts (see the module docstring)."""
    origin = spec.origin
    cache = {}
    extremes = {}
    # a swept criterion first: the other parameters are checked under each of its values, so a bad
    # criterion value must be named as such, not as the first other parameter's
    sets_criterion = lambda q: any(t.keys == ("criterion",) for t, _ in q.targets)   # noqa: E731
    for p in sorted(spec.all_parameters, key=lambda q: not sets_criterion(q)):
        section = "cross" if p in spec.cross else "parameters"
        where = f"{origin}: {section}.{_fmt_key(p.name)}"
        if p.discrete:
            checks = [("value", v) for v in p.values]
            nums = [v for v in p.values if _is_number(v)]
            ext = ([min(nums), max(nums)] if nums and len(nums) == len(p.values) and p.dist == "values"
                   else list(p.values))
        else:
            lo, hi = p.low, p.high
            if not math.isfinite(lo) or not math.isfinite(hi):   # an untruncated normal: what was drawn
                col = columns[p.name]
                lo = float(np.min(col)) if not math.isfinite(lo) else lo
                hi = float(np.max(col)) if not math.isfinite(hi) else hi
            checks = [("low" if p.dist != "normal" else "lowest value", lo),
                      ("high" if p.dist != "normal" else "highest value", hi)]
            ext = [lo, hi]
        crit = [q for q in spec.all_parameters if q is not p and any(t.keys == ("criterion",) for t, _ in q.targets)]
        contexts = [[(crit[0], c)] for c in crit[0].values] if crit else [[]]   # a swept criterion has no base
        for what, v in checks:
            err = next((e for ctx in contexts if (e := _check_assignment(spec, ctx + [(p, v)], cache))), None)
            if err is not None:
                raise SpecError(f"{where}: {what} {v!r} is out of the field's valid range: {err}")
        extremes[p.name] = (p, list(dict.fromkeys(ext)))
    axes = list(extremes.values())
    if len(axes) < 2:
        return
    n_corners = int(np.prod([len(e) for _, e in axes]))
    if n_corners <= MAX_CORNER_CHECKS:
        corners = itertools.product(*[[(p, v) for v in e] for p, e in axes])
    else:
        rng = np.random.default_rng(spec.seed)
        corners = ([(p, e[rng.integers(len(e))]) for p, e in axes] for _ in range(MAX_CORNER_CHECKS))
    for corner in corners:
        err = _check_assignment(spec, list(corner), cache)
        if err is not None:
            at = ", ".join(f"{p.name} = {v!r}" for p, v in corner)
            raise SpecError(f"{origin}: parameters: the corner {at} is not a valid run: {err}")
