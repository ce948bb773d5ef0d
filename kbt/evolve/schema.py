"""The checkpoint's one schema: every key, type and range a resumed run relies on.

`load_checkpoint` reads and validates checkpoint.json; anything else than a
checkpoint kbt evolve wrote (or could have written) is one UsageError line
naming the file and the key path (`lineages[0].population[3].fitness`).
After validation, resuming cannot fail on a type or a range.

Rules beyond JSON types: integers are JSON integers (not 2.0, not true);
numbers are finite (NaN, Infinity and 1e400 are refused; JSON has no NaN);
lists have the lengths the configuration implies; every tree text parses
(checked when the individuals are rebuilt, which names lineage and
individual); the world passes `World.from_dict`.
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path

from ..errors import KbtError, UsageError
from ..io import read_file

MAX_TEXT = 1 << 16  # longest tree text: far above any tree the kilobot's 1 KB can hold


class Invalid(Exception):
    def __init__(self, where: str, message: str):
        super().__init__(f"{where}: {message}")


def _int(v, where: str, lo: int | None = None, hi: int | None = None) -> int:
    if type(v) is not int:
        raise Invalid(where, f"must be a whole number, got {_show(v)}")
    if lo is not None and v < lo:
        raise Invalid(where, f"must be at least {lo}, got {v}")
    if hi is not None and v > hi:
        raise Invalid(where, f"must be at most {hi}, got {v}")
    return v


def _num(v, where: str, lo: float | None = None, hi: float | None = None) -> float:
    if type(v) not in (int, float):
        raise Invalid(where, f"must be a number, got {_show(v)}")
    if not math.isfinite(v):
        raise Invalid(where, f"must be a finite number, got {v}")
    if lo is not None and v < lo:
        raise Invalid(where, f"must be at least {lo}, got {v}")
    if hi is not None and v > hi:
        raise Invalid(where, f"must be at most {hi}, got {v}")
    return float(v)


def _str(v, where: str) -> str:
    if not isinstance(v, str):
        raise Invalid(where, f"must be a string, got {_show(v)}")
    if len(v) > MAX_TEXT:
        raise Invalid(where, f"is {len(v)} characters long, at most {MAX_TEXT}")
    return v


def _list(v, where: str, length: int | None = None, most: int | None = None) -> list:
    if not isinstance(v, list):
        raise Invalid(where, f"must be a list, got {_show(v)}")
    if length is not None and len(v) != length:
        raise Invalid(where, f"must have {length} entries, has {len(v)}")
    if most is not None and len(v) > most:
        raise Invalid(where, f"must have at most {most} entries, has {len(v)}")
    return v


def _dict(v, where: str, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
    if not isinstance(v, dict):
        raise Invalid(where, f"must be an object, got {_show(v)}")
    missing = [k for k in required if k not in v]
    if missing:
        raise Invalid(where, f"missing key {missing[0]!r}")
    unknown = sorted(set(v) - set(required) - set(optional))
    if unknown:
        raise Invalid(where, f"unknown key {unknown[0]!r}")
    return v


def _show(v) -> str:
    text = json.dumps(v, allow_nan=True) if not isinstance(v, (dict, list)) else type(v).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def load_checkpoint(path: Path) -> dict:
    """The validated checkpoint in `path` (a UsageError line for anything else)."""
    from .run import CHECKPOINT, FORMAT, VERSION

    text = read_file(path, missing=f"{path.parent}: no {CHECKPOINT} here, nothing to resume")
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as err:
        raise UsageError(f"{path}:{err.lineno}:{err.colno}: not valid JSON: {err.msg}") from None
    except ValueError as err:
        raise UsageError(f"{path}: not valid JSON: {err}") from None
    except RecursionError:
        raise UsageError(f"{path}: not a kbt evolve checkpoint (JSON nested too deeply)") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UsageError(f"{path}: not a kbt evolve checkpoint")
    if data.get("version") != VERSION:
        raise UsageError(f"{path}: checkpoint version {_show(data.get('version'))}, this kbt reads {VERSION}")
    try:
        validate(data)
    except Invalid as err:
        raise UsageError(f"{path}: not a valid kbt evolve checkpoint: {err}") from None
    except KbtError as err:
        raise UsageError(f"{path}: not a valid kbt evolve checkpoint: {err}") from None
    return data


def validate(data: dict) -> None:
    """Raise Invalid (or a KbtError for the world) unless `data` is a well-formed checkpoint."""
    from .operators import Variation
    from .run import HISTORY_COLUMNS, STRATEGIES, EvolveConfig

    _dict(data, "checkpoint", ("format", "version", "config", "generation", "elapsed", "evaluations",
                               "lineages", "hall_of_fame", "final"))
    # ---- config
    names = tuple(f.name for f in fields(EvolveConfig))
    cfg = _dict(data["config"], "config", ("generations", "population", "lineages", "final_runs", "seed",
                                           "hof_size", "variation", "world", "command"), names)
    gens = _int(cfg["generations"], "config.generations", 1, 10**9)
    pop = _int(cfg["population"], "config.population", 2, 10**6)
    n_lin = _int(cfg["lineages"], "config.lineages", 1, 10**5)
    _int(cfg["final_runs"], "config.final_runs", 0, 10**9)
    _int(cfg["seed"], "config.seed", 0)
    hof = _int(cfg["hof_size"], "config.hof_size", 1, 10**6)
    _str(cfg["command"], "config.command")
    if "strategy" in cfg and cfg["strategy"] not in STRATEGIES:
        raise Invalid("config.strategy", f"must be one of {', '.join(STRATEGIES)}, got {_show(cfg['strategy'])}")
    for key in ("migration_interval", "migrants"):
        if key in cfg:
            _int(cfg[key], f"config.{key}", 1, 10**9)
    if "max_simulations" in cfg:
        _int(cfg["max_simulations"], "config.max_simulations", 0)
    if "savings" in cfg and type(cfg["savings"]) is not bool:
        raise Invalid("config.savings", f"must be true or false, got {_show(cfg['savings'])}")
    vnames = tuple(f.name for f in fields(Variation))
    var = _dict(cfg["variation"], "config.variation", (), vnames)
    for key in vnames:
        if key not in var:
            continue
        if isinstance(getattr(Variation(), key), int):
            _int(var[key], f"config.variation.{key}", 0, 10**6)
        else:
            _num(var[key], f"config.variation.{key}", 0.0, 1.0)
    if not isinstance(cfg["world"], dict):
        raise Invalid("config.world", f"must be an object, got {_show(cfg['world'])}")
    from ..sim import World

    World.from_dict(cfg["world"], "config.world")
    # ---- progress
    gen = _int(data["generation"], "generation", -1, gens - 1)
    _num(data["elapsed"], "elapsed", 0.0)
    _int(data["evaluations"], "evaluations", 0)
    noise = cfg.get("strategy") == "noise"
    lineages = _list(data["lineages"], "lineages", n_lin if gen >= 0 else 0)
    for li, lin in enumerate(lineages):
        w = f"lineages[{li}]"
        _dict(lin, w, ("index", "rng", "population", "history"))
        _int(lin["index"], f"{w}.index", li, li)
        _rng(lin["rng"], f"{w}.rng")
        for j, p in enumerate(_list(lin["population"], f"{w}.population", pop)):
            pw = f"{w}.population[{j}]"
            _dict(p, pw, ("tree", "fitness", "born"), ("evals",))
            _str(p["tree"], f"{pw}.tree")
            _num(p["fitness"], f"{pw}.fitness")
            _int(p["born"], f"{pw}.born", 0, gen)
            if noise:
                if "evals" not in p:
                    raise Invalid(pw, "missing key 'evals' (strategy noise)")
                for k, x in enumerate(_list(p["evals"], f"{pw}.evals", most=gens)):
                    _num(x, f"{pw}.evals[{k}]")
                if not p["evals"]:
                    raise Invalid(f"{pw}.evals", "must not be empty")
        for g, row in enumerate(_list(lin["history"], f"{w}.history", gen + 1)):
            rw = f"{w}.history[{g}]"
            _dict(row, rw, tuple(c for c in HISTORY_COLUMNS if c not in ("static", "merged", "saved")),
                  ("static", "merged", "saved"))
            _int(row["lineage"], f"{rw}.lineage", li, li)
            _int(row["generation"], f"{rw}.generation", g, g)
            for c in HISTORY_COLUMNS[2:]:
                if c in row:
                    _num(row[c], f"{rw}.{c}")
            for c in ("evaluations", "cached", "static", "merged", "simulations", "saved", "nodes_max",
                      "depth_max"):
                if c in row:
                    _int(row[c], f"{rw}.{c}", 0)
            row.setdefault("static", 0)
            row.setdefault("merged", 0)
            row.setdefault("saved", 0)
    for k, b in enumerate(_list(data["hall_of_fame"], "hall_of_fame", most=hof)):
        w = f"hall_of_fame[{k}]"
        _dict(b, w, ("tree", "fitness", "lineage", "generation"))
        _str(b["tree"], f"{w}.tree")
        _num(b["fitness"], f"{w}.fitness")
        _int(b["lineage"], f"{w}.lineage", 0, n_lin - 1)
        _int(b["generation"], f"{w}.generation", 0, max(gen, 0))
    final = data["final"]
    if final is not None:
        if gen < 0:
            raise Invalid("final", "a run with no generation has no final re-evaluation")
        _final(final, n_lin, gen)


_ENTRY = ("lineage", "tree", "generation", "evolution_fitness", "seed", "runs", "mean", "std", "sem",
          "fitness")


def _entry(e, w: str, n_lin: int, gen: int, required: tuple[str, ...]) -> None:
    _dict(e, w, required, _ENTRY + ("lineages",))
    if "lineage" in e:
        _int(e["lineage"], f"{w}.lineage", 0, n_lin - 1)
    if "tree" in e:
        _str(e["tree"], f"{w}.tree")
    if "generation" in e:
        _int(e["generation"], f"{w}.generation", 0, gen)
    runs = _int(e["runs"], f"{w}.runs", 0, 10**9)
    _int(e["seed"], f"{w}.seed", 0)
    for key in ("evolution_fitness", "mean", "std", "sem"):
        if key in e:
            _num(e[key], f"{w}.{key}")
    if "fitness" in e:
        for k, x in enumerate(_list(e["fitness"], f"{w}.fitness", runs)):
            _num(x, f"{w}.fitness[{k}]")


def _final(final, n_lin: int, gen: int) -> None:
    if not isinstance(final, dict):
        raise Invalid("final", f"must be an object or null, got {_show(final)}")
    complete = "tree" in final
    base = ("seed", "runs")
    # Complete: the overall best's entry (older runs: without `lineages`, `sem`).
    need = base + ("tree", "lineage", "generation", "evolution_fitness", "mean", "std", "fitness") \
        if complete else base + ("lineages",)
    _entry(final, "final", n_lin, gen, need)
    lins = final.get("lineages")
    if lins is None:
        return
    seen = set()
    for k, e in enumerate(_list(lins, "final.lineages", most=n_lin)):
        w = f"final.lineages[{k}]"
        _entry(e, w, n_lin, gen, _ENTRY)
        if "lineages" in e:
            raise Invalid(w, "unknown key 'lineages'")
        if e["lineage"] in seen:
            raise Invalid(f"{w}.lineage", f"lineage {e['lineage']} twice")
        seen.add(e["lineage"])
    if complete and len(seen) != n_lin:
        raise Invalid("final.lineages", f"must have {n_lin} entries, has {len(seen)}")


def _rng(v, where: str) -> None:
    import random

    _list(v, where, 3)
    _int(v[0], f"{where}[0]", 3, 3)
    internal = _list(v[1], f"{where}[1]", 625)
    for k, x in enumerate(internal):
        _int(x, f"{where}[1][{k}]", 0, 2**32 - 1)
    if internal[-1] > 624:
        raise Invalid(f"{where}[1][624]", f"must be at most 624, got {internal[-1]}")
    if v[2] is not None:
        _num(v[2], f"{where}[2]")
    try:
        random.Random().setstate((3, tuple(internal), v[2]))
    except (ValueError, TypeError, OverflowError) as err:
        raise Invalid(where, f"not a Python random state ({err})") from None
