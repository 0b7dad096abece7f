"""Estimators by name: the built-ins, those that installed packages declare, and a user's
own class named as ``module:Class``.

Three sources, looked up in this order (as pytest finds its plugins):

1. the built-in estimators (:data:`REGISTRY`; :data:`DECENTRALIZED` and
   :data:`CENTRALIZED` name its two kinds; the pair's own names:
   :data:`~coopfg.estimators.pair.PAIR_NAMES`);
2. the entry-point group ``coopfg.estimators`` of every installed distribution: a package
   whose ``pyproject.toml`` says ::

       [project.entry-points."coopfg.estimators"]
       double-ekf = "my_filters.double:DoubleRangeEKF"

   makes ``double-ekf`` a name every command and :func:`make_estimator` know, once it is
   ``pip install``-ed;
3. a class on the import path, given as ``module:Class`` (``--estimators
   my_filters.double:DoubleRangeEKF``): :func:`register` imports it and makes its
   ``name`` known, also to the worker processes this process starts (they inherit
   ``COOPFG_ESTIMATORS``, as pytest's workers inherit ``PYTEST_PLUGINS``). A module in the
   current folder is found there too. A dask cluster on other machines needs the package
   installed on them (entry points).

A class is an :class:`~coopfg.estimators.base.Estimator`, the one interface: a whole-team
estimator, or a range rule (:class:`~coopfg.estimators.decentralized.DecentralizedFilter`)
that every agent applies to each partner's broadcast. Every one runs on every team, the pair
included: :func:`make_estimator` makes it, :func:`make_pair_estimator` its pair view (A2's
rows, :class:`~coopfg.estimators.pair.PairView`), which the pair's reports read.

The code of every estimator from outside coopfg is part of what a result is a result of:
:func:`plugin_code` (its files' digests and text) enters the sweep fingerprint and
``run_info.json`` (:mod:`coopfg.tools.provenance`), so that editing it reruns what it made.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib
import importlib.util
import inspect
import os
import re
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from coopfg.config import FilterConfig
from coopfg.estimators.base import Estimator
from coopfg.estimators.pair import PAIR_NAMES, PairView

#: the entry-point group an installed package declares its estimators in
ENTRY_POINT_GROUP = "coopfg.estimators"
#: how this process passes the ``module:Class`` estimators it registered to its workers:
#: ``name=module:Class`` entries, comma-separated
ENV_VAR = "COOPFG_ESTIMATORS"
#: an estimator's name, as the built-ins spell theirs (it names files and table rows)
NAME_PATTERN = re.compile(r"[a-z0-9][a-z0-9_.+-]{0,47}")
#: in ``--estimators``, every built-in estimator
ALL = "all"
#: the rows of the posterior Cramer-Rao bounds (filtering, smoothing) beside the estimators'
BOUNDS = ("pcrlb", "pcrlb-smoother")
#: names the commands give other rows or meanings: no estimator may take one
RESERVED = (ALL, *BOUNDS)


class EstimatorError(ValueError):
    """A name or class that is no usable estimator here, in one line."""


#: the decentralized built-ins (range rules every agent runs), name -> "module:Class"
_DECENTRALIZED = {
    "ut-sci": "coopfg.estimators.ut_sci:UTSCIFilter",
    "ut-sci-radial": "coopfg.estimators.ut_sci_radial:UTSCIRadialFilter",
    "ut-ci": "coopfg.baselines.ci:UTCIFilter",
    "naive-ut-kf": "coopfg.baselines.naive_ut_kf:NaiveUTKFFilter",
    "naive-ekf": "coopfg.baselines.naive_ekf:NaiveEKFFilter",
    "solo": "coopfg.baselines.solo:SoloFilter",
    "ut-ici": "coopfg.baselines.ut_ici:UTICIFilter",
    "dci": "coopfg.baselines.dci:DCIFilter",
    "bda": "coopfg.baselines.bda:BDA",
    "dmv": "coopfg.baselines.dmv:DMV",
    "gs-ci": "coopfg.baselines.gs_ci:GSCI",
}
#: the centralized references, name -> "module:Class"
_CENTRALIZED = {
    "central-ekf": "coopfg.baselines.central_ekf:CentralEKF",
    "isam2": "coopfg.baselines.isam2:ISAM2Causal",
    "isam2-smoother": "coopfg.baselines.isam2:ISAM2Smoother",
    "isam2-matched": "coopfg.baselines.isam2:ISAM2Matched",
    "central-ekf-matched": "coopfg.baselines.central_ekf:CentralEKFMatched",
    "pf": "coopfg.baselines.pf:ParticleFilter",
}
#: built-ins run only where named: not in the default lists nor in ``all`` (``pf``: a
#: reference for teams of at most three moving agents besides the anchors, whose cost grows
#: with its particles)
OPT_IN = ("pf",)
#: every built-in estimator, name -> "module:Class", imported on first use so that the
#: registry costs nothing: the decentralized ones, then the centralized
REGISTRY: dict[str, str] = {**_DECENTRALIZED, **_CENTRALIZED}
#: the names of the two kinds (each runs on every team)
DECENTRALIZED = tuple(_DECENTRALIZED)
CENTRALIZED = tuple(_CENTRALIZED)
#: the pair's names (:data:`~coopfg.estimators.pair.PAIR_NAMES`) as a team knows them
TEAM_ALIASES = {pair: team for team, pair in PAIR_NAMES.items()}


def _load_builtin(spec: str) -> type:
    module, cls = spec.split(":")
    return getattr(importlib.import_module(module), cls)


def pair_estimators() -> list[str]:
    """The built-in estimators by the pair's names
    (:data:`~coopfg.estimators.pair.PAIR_NAMES`), in the pair's report order: the agent
    alone, ``a2-only``, last, as the paper's tables have it."""
    alone = [PAIR_NAMES[n] for n in REGISTRY if n in PAIR_NAMES]
    return [n for n in REGISTRY if n not in PAIR_NAMES and n not in OPT_IN] + alone


def available_estimators() -> list[str]:
    """The pair's built-in estimators (:func:`pair_estimators`), then those from outside
    coopfg that this process knows (installed entry points, registered ``module:Class``)."""
    return [*pair_estimators(), *plugin_names()]


def team_estimators() -> list[str]:
    """Every built-in estimator's name as a team knows it: the decentralized ones, then the
    centralized (without the :data:`OPT_IN` ones)."""
    return [n for n in REGISTRY if n not in OPT_IN]


def make_estimator(name: str, filter_config: FilterConfig | None = None) -> Estimator:
    """The estimator called ``name`` (a team's name or the pair's, :data:`TEAM_ALIASES`): a
    built-in, an installed entry point, a registered or a ``module:Class`` one.
    :class:`EstimatorError` (a ValueError) in one line otherwise."""
    name = TEAM_ALIASES.get(name, name)
    if name in REGISTRY:
        return _load_builtin(REGISTRY[name])(filter_config)
    return plugin_class(resolve(name))(filter_config)


def make_pair_estimator(name: str, filter_config: FilterConfig | None = None) -> PairView:
    """The estimator called ``name`` on the pair (:class:`~coopfg.estimators.pair.PairView`:
    A2's estimates of the pair, its team of two), reported by
    the pair's name (:data:`~coopfg.estimators.pair.PAIR_NAMES`)."""
    return PairView(make_estimator(name, filter_config))


def builtin_names() -> list[str]:
    """Every built-in estimator's name, the teams' and the pair's."""
    return list(dict.fromkeys([*REGISTRY, *TEAM_ALIASES]))


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, metadata.EntryPoint]:
    found: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def _registered() -> dict[str, str]:
    """name -> 'module:Class' of the classes :func:`register` made known (here or in the
    process that started this one)."""
    out: dict[str, str] = {}
    for item in os.environ.get(ENV_VAR, "").split(","):
        name, _, spec = item.strip().partition("=")
        if name and spec:
            out[name] = spec
    return out


def plugin_names() -> list[str]:
    """The names of the estimators from outside coopfg: installed entry points, then the
    classes registered by ``module:Class``; a built-in name is never shadowed."""
    builtin = set(builtin_names())
    return [n for n in dict.fromkeys([*_entry_points(), *_registered()]) if n not in builtin]


def known_names() -> list[str]:
    """Every estimator name this process knows: built-in, installed, registered."""
    return [*builtin_names(), *plugin_names()]


def _import_class(spec: str) -> type:
    """The class ``module:Class`` names; :class:`EstimatorError` in one line otherwise."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise EstimatorError(f"{spec!r} is no 'module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        here = os.getcwd()
        top = module_name.split(".")[0]
        if err.name == top and here not in sys.path and (
            Path(here, f"{top}.py").is_file() or Path(here, top, "__init__.py").is_file()
        ):
            sys.path.append(here)  # a module in the current folder, as `python -m` finds it
            return _import_class(spec)
        named = module_name.split(".")
        if err.name not in {".".join(named[: i + 1]) for i in range(len(named))}:
            # the module exists and itself imports one that does not
            raise EstimatorError(f"{spec!r}: importing {module_name} failed: it imports "
                                 f"{err.name!r}, which is not installed here") from None
        raise EstimatorError(f"{spec!r}: no module {err.name!r} on the import path "
                             "(install its package, or set PYTHONPATH)") from None
    except Exception as err:  # the user's module failed to import: say where, in one line
        raise EstimatorError(f"{spec!r}: importing {module_name} failed: "
                             f"{type(err).__name__}: {err}") from None
    obj = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise EstimatorError(f"{spec!r}: {module_name} has no {attr!r}")
    return obj


def _checked(cls: object, where: str) -> type:
    """``cls`` if it is an estimator class with a usable ``name``."""
    if not (inspect.isclass(cls) and issubclass(cls, Estimator)):
        raise EstimatorError(f"{where}: {cls!r} is no subclass of coopfg's Estimator "
                             "(coopfg.estimators.base) nor a range rule (DecentralizedFilter)")
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise EstimatorError(f"{where}: {cls.__name__} does not implement {missing}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise EstimatorError(f"{where}: {cls.__name__}.name must be a short lower-case "
                             f"name such as 'my-filter' (got {name!r})")
    if name in RESERVED:
        raise EstimatorError(f"{where}: {cls.__name__}.name {name!r} means something else "
                             f"to every command ({', '.join(RESERVED)}); give it a name of "
                             "its own")
    if not isinstance(getattr(cls, "summary", None), str):
        raise EstimatorError(f"{where}: {cls.__name__}.summary must be a one-line text")
    return cls


def register(spec: str) -> str:
    """Make the class ``module:Class`` an estimator by its ``name`` (here and in the
    workers this process starts) and return that name. Its name must be no built-in's nor
    another registered class's."""
    cls = _checked(_import_class(spec), spec)
    name = cls.name
    if name in builtin_names():
        raise EstimatorError(f"{spec!r} calls itself {name!r}, a built-in estimator's name; "
                             "give it a name of its own")
    if name in _entry_points():
        ep = _entry_points()[name]
        if ep.value.replace(" ", "") != spec:
            raise EstimatorError(f"{spec!r} calls itself {name!r}, which the installed "
                                 f"{ep.value!r} is already")
        return name
    known = _registered()
    if known.get(name, spec) != spec:
        raise EstimatorError(f"{spec!r} calls itself {name!r}, as {known[name]!r} does")
    known[name] = spec
    os.environ[ENV_VAR] = ",".join(f"{n}={s}" for n, s in known.items())
    return name


def resolve(name_or_spec: str) -> str:
    """The estimator name a user's word stands for: a known name as it is, a
    ``module:Class`` registered (:func:`register`); :class:`EstimatorError` naming the
    nearest known name otherwise."""
    word = name_or_spec.strip()
    if ":" in word:
        word = register(word)
    elif word not in known_names():
        raise EstimatorError(unknown(word, known_names()))
    if is_plugin(word):
        plugin_class(word)  # loaded now: a broken one is told before any work starts
    return word


def unknown(word: str, known: list[str]) -> str:
    """The line for a word that is no estimator: it, and the nearest name (a typo's fix)."""
    lower = {k.lower(): k for k in known}
    near = difflib.get_close_matches(word.lower(), list(lower), n=1, cutoff=0.6)
    hint = f"did you mean {lower[near[0]]!r}?" if near else "none is close; --help lists them"
    return (f"there is no {word!r} ({hint}; your own estimator: 'module:Class' or an "
            f"installed '{ENTRY_POINT_GROUP}' entry point)")


#: the estimators from outside coopfg this process has loaded, in order: what its results
#: may be results of (:func:`used_plugins`)
_USED: dict[str, None] = {}


def used_plugins() -> list[str]:
    """The estimators from outside coopfg this process has loaded (:func:`plugin_class`)."""
    return list(_USED)


def plugin_class(name: str) -> type:
    """The class of the estimator from outside coopfg called ``name``."""
    cls = _load(name)
    _USED[name] = None
    return cls


def _load(name: str) -> type:
    if name in _registered():
        return _checked(_import_class(_registered()[name]), _registered()[name])
    ep = _entry_points().get(name)
    if ep is None:
        raise EstimatorError(unknown(name, known_names()))
    where = f"entry point {name!r} ({ep.value})"
    try:
        cls = ep.load()
    except Exception as err:
        raise EstimatorError(f"{where}: loading failed: {type(err).__name__}: {err}") from None
    cls = _checked(cls, where)
    if cls.name != name:
        raise EstimatorError(f"{where}: the class calls itself {cls.name!r}; the entry "
                             "point's name and the class's name must agree")
    return cls


def is_plugin(name: str) -> bool:
    return name not in builtin_names() and name in plugin_names()


def _source_files(cls: type) -> list[Path]:
    """The files of ``cls`` and of every class it inherits from outside coopfg: the whole
    package where a class lives in one (its helpers are its code too), else its module."""
    baselines = importlib.util.find_spec("coopfg.baselines")
    ours = (Path(__file__).resolve().parents[1], Path(baselines.origin).resolve().parent)
    files: set[Path] = set()
    for c in inspect.getmro(cls):
        top_name = c.__module__.split(".")[0]
        if top_name in sys.stdlib_module_names or top_name == "builtins":
            continue
        path = getattr(sys.modules.get(c.__module__), "__file__", None)
        if path is None or not path.endswith(".py"):
            continue
        path = Path(path).resolve()
        if any(path.is_relative_to(root) for root in ours):
            continue
        top_file = getattr(sys.modules.get(top_name), "__file__", None)
        if top_file and Path(top_file).name == "__init__.py":
            root = Path(top_file).resolve().parent
            files.update(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
        else:
            files.add(path)
    return sorted(files)


def plugin_code(names) -> dict[str, dict]:
    """For each estimator of ``names`` from outside coopfg: its class ('module:Class'),
    and each of its files' path, SHA-256 and text (what :mod:`coopfg.tools.provenance`
    records and the sweep fingerprint covers). Built-in names are left out (coopfg's own
    digest covers them)."""
    out: dict[str, dict] = {}
    for name in names:
        if not is_plugin(name):
            continue
        cls = plugin_class(name)
        files = {}
        for path in _source_files(cls):
            data = path.read_bytes()
            files[str(path)] = {"sha256": hashlib.sha256(data).hexdigest(),
                                "text": data.decode("utf-8", errors="replace")}
        out[name] = {"class": f"{cls.__module__}:{cls.__qualname__}", "files": files}
    return out


def plugin_digest(names) -> str:
    """One SHA-256 over :func:`plugin_code` of ``names`` (empty for built-ins only)."""
    code = plugin_code(names)
    if not code:
        return ""
    h = hashlib.sha256()
    for name in sorted(code):
        h.update(f"{name}\0{code[name]['class']}\0".encode())
        for path in sorted(code[name]["files"]):
            h.update(f"{path}\0{code[name]['files'][path]['sha256']}\0".encode())
    return h.hexdigest()
