"""``srm sweep SPEC.toml --out DIR``: parameter studies on Dask distributed, one task per result.

A spec (TOML, see ``experiments/studies/``) names a base parameter profile, axes over any
parameter of models/srm.toml, estimator hyperparameters, seeds, reference families and the
stages to compute. It expands into a graph of tasks of five kinds:

    identify  (params, seed)                       -> tasks/KEY/identification.json
    data      (params, band, seed, data size)      -> tasks/KEY/data.npz|.json   <- identify
    train     (band, hidden units, epochs, ...)    -> tasks/KEY/estimator.pt     <- data
    evaluate  (twin params, scheme, reference)     -> RMSE of one closed loop    <- identify, train
    simulate  (params, seed, seconds)              -> an open-loop run (smoke tests, bench)

A task's key is the sha256 of the canonical JSON of its inputs: its kind, the parameters'
``SRMParams.digest()``, its hyperparameters and seed, and its upstream tasks' keys. Every task
writes its files and last, atomically, ``tasks/KEY/result.json`` (sealed with its content
digest); a task is done when that file is there and verifies. A rerun, after a crash, Ctrl-C or
a lost worker, computes only the tasks without one. Equal inputs give equal keys, so a task that
two branches of the study share (the nominal twin's identification, the baseline controller
that no estimator feeds) runs once.

A task that raises is recorded (``tasks/KEY/error.json``: its error type and message, and in its
row of ``results.parquet``), never stops the sweep; its downstream tasks are recorded as failed
upstream, and a rerun tries them again. Tasks run single-threaded (one torch thread, one BatchTwin
thread), so N workers mean N cores.

Clusters: ``local`` (default) starts a ``distributed.LocalCluster`` with one single-threaded worker
process per core (``--workers N``); ``tcp://HOST:8786`` joins a running scheduler (``dask
scheduler``, ``dask worker tcp://HOST:8786 --nthreads 1``; DIR must be on a file system every
worker sees); ``slurm`` builds a ``dask_jobqueue.SLURMCluster`` from the spec's
``[cluster.slurm]`` table.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import hashlib
import io
import itertools
import json
import logging
import math
import os
import time
import tomllib
import traceback
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from srm.control.classifier import W_L
from srm.experiments.progress import header, snapshot, stage, summary
from srm.learn.bands import MODELS_DIR, PAPER_BANDS, Band, Bands, bands_from_entries, load_bands
from srm.twin.atomic import (
    FileCheck,
    atomic_write,
    atomic_write_json,
    atomic_write_text,
    content_digest,
    seal_json,
)
from srm.twin.params import PROFILES, ParameterError, SRMParams, from_dict, load_params, to_dict

TASKS_DIR = "tasks"  # DIR/tasks/KEY/
RESULT = "result.json"  # DIR/tasks/KEY/result.json: written last, sealed
ERROR = "error.json"  # DIR/tasks/KEY/error.json: a failure's type, message and traceback
RESULTS_PARQUET = "results.parquet"
SWEEP_MD = "sweep.md"
SWEEP_JSON = "sweep.json"  # the resolved spec and the run's counts
TASK_FORMAT = "srm-sweep-task/1"  # in every key: a change to what a task computes bumps it
# In every evaluate key: "rmse" is the sensor's x1 against the reference as commanded (the
# paper's measurement), beside the true-x1 and smoothed-reference scores (ClosedLoopResult.scores);
# every reference smoothed only over the steps' 0.5 s blend (control.references.DEFAULT_BLEND)
EVALUATE_FORMAT = "scores/3"
KINDS = ("identify", "data", "train", "evaluate", "simulate")
STAGES = ("identify", "train", "evaluate")  # what a spec may ask for (data comes with train)
BANDS = ("low_omega", "high_omega")
SCHEME_BANDS = {
    "baseline": (),
    "low_omega": ("low_omega",),
    "high_omega": ("high_omega",),
    "multi_modal": ("low_omega", "high_omega"),
    # srm.experiments.track.VARIANTS: the evaluation's variants and ablations
    "multi_modal_causal": ("low_omega", "high_omega"),
    "multi_modal_realtime": ("low_omega", "high_omega"),
    "baseline_lyapunov": (),
    "mixed": ("mixed",),  # one LSTM trained on both bands' data (a train task over both)
    "oracle": (),
    "oracle_element": (),
    # beyond two modes: the spec's bands table (``bands``), every band (``scheme_bands``)
    "multi_band": (),
    "frequency_aware": ("frequency_aware",),  # one LSTM reading f_ref, on every band's data
}
TABLE_SCHEMES = ("multi_band", "frequency_aware")  # the schemes that read the spec's bands table
REPORTS = ("table", "tradeoff", "conditions")
FAMILIES = ("sine", "step", "combined", "chirp", "triangle", "random", "blocks")
COMBINED_KEYS = ("step_levels", "dwell", "sine_amplitude", "sine_frequencies", "sine_periods")
MIN_REFERENCE_S = 10.0  # s: the multi-modal classifier's 8 s window fits in every reference
SLURM_KEYS: dict[str, type | tuple[type, ...]] = {
    "queue": str,
    "account": str,
    "cores": int,
    "processes": int,
    "memory": str,
    "walltime": str,
    "job_extra_directives": list,
    "job_script_prologue": list,
    "local_directory": str,
    "log_directory": str,
    "python": str,
    "interface": str,
}
SPEC_KEYS = (
    "name",
    "profile",
    "params",
    "set",
    "seeds",
    "stages",
    "vary",
    "axes",
    "identify",
    "estimator",
    "bands",
    "evaluate",
    "robustness",
    "report",
    "cluster",
    "quick",
    "description",
)


# ------------------------------------------------------------------------------------------------
# The spec


@dataclass(frozen=True)
class Hyper:
    """One estimator hyperparameter point (what a train task is made of, with the band)."""

    hidden_units: int
    epochs: int
    data_minutes: float

    def label(self) -> dict[str, Any]:
        return {
            "hidden_units": self.hidden_units,
            "epochs": self.epochs,
            "data_minutes": self.data_minutes,
        }


@dataclass(frozen=True)
class Spec:
    """A parsed, validated sweep spec (``load_spec``)."""

    path: str
    name: str
    profile: str
    params_path: str | None
    sets: tuple[str, ...]
    seeds: tuple[int, ...]
    stages: tuple[str, ...]
    vary: (
        str  # "pipeline": identify, train and evaluate all on the axes' twin; "twin": evaluate only
    )
    axes: tuple[tuple[tuple[str, ...], tuple[tuple[Any, ...], ...]], ...]  # (names, value tuples)
    identify: dict[str, Any]
    estimator: dict[str, Any]
    hypers: tuple[Hyper, ...]
    bands: Bands  # the table of the N-band schemes (TABLE_SCHEMES); the paper's two by default
    evaluate: dict[str, Any]
    references: tuple[dict[str, Any], ...]  # one per closed-loop reference, expanded
    # per reference: the (schemes, k_i) it runs (evaluate.schemes and .k_i unless it names its own)
    reference_runs: tuple[tuple[tuple[str, ...], tuple[float, ...]], ...]
    # twins drawn around each condition's by srm.twin.profiles.perturb, tracked with its estimators
    robustness: dict[str, Any]
    report: dict[str, Any]
    slurm: dict[str, Any]
    quick: bool
    raw: dict[str, Any] = field(repr=False)

    def base_params(self) -> SRMParams:
        return load_params(self.params_path, sets=self.sets, profile=self.profile)

    def conditions(self) -> list[dict[str, Any]]:
        """Every point of the parameter axes: {"section.key": value}."""
        if not self.axes:
            return [{}]
        out = []
        for combo in itertools.product(*(values for _, values in self.axes)):
            point: dict[str, Any] = {}
            for (names, _), values in zip(self.axes, combo, strict=True):
                point.update(zip(names, values, strict=True))
            out.append(point)
        return out


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def with_values(params: SRMParams, point: Mapping[str, Any]) -> SRMParams:
    """``params`` with ``{"section.key": value}`` laid over; ParameterError names a bad one."""
    over: dict[str, dict[str, Any]] = {}
    for name, value in point.items():
        section, _, key = name.partition(".")
        over.setdefault(section, {})[key] = value
    return from_dict(_merge(to_dict(params), over))


def _listed(check: FileCheck, table: dict[str, Any], key: str, default: Any, field: str) -> list:
    value = table.get(key, default)
    return list(value) if isinstance(value, list) else [value]


def load_spec(path: str | Path, *, quick: bool = False) -> Spec:
    """Read and validate a sweep spec; with ``quick`` its ``[quick]`` table is laid over it first.

    Each error is one ValueError naming the spec, the field, its value and what is allowed."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"sweep spec not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    return parse_spec(raw, path=path, quick=quick)


def parse_spec(raw: dict[str, Any], *, path: str | Path = "<spec>", quick: bool = False) -> Spec:
    """``load_spec`` on an already parsed TOML table."""
    check = FileCheck(path, "fix the spec (see experiments/studies/*.toml)")
    unknown = sorted(set(raw) - set(SPEC_KEYS))
    if unknown:
        raise check.error(unknown[0], raw[unknown[0]], f"one of the spec's keys {SPEC_KEYS}")
    data = dict(raw)
    over = data.pop("quick", {})
    check.mapping(over, "quick")
    if quick:
        if not over:
            raise check.error("quick", over, "a [quick] table (the spec has none for --quick)")
        data = _merge(data, over)
    name = check.string(data.get("name", Path(path).stem), "name")
    profile = check.string(data.get("profile", "lab"), "profile", tuple(sorted(PROFILES)))
    params_path = data.get("params")
    if params_path is not None:
        params_path = str((Path(path).parent / check.string(params_path, "params")).resolve())
    sets = tuple(check.strings(data.get("set", []), "set"))
    try:
        base = load_params(params_path, sets=sets, profile=profile)
    except ParameterError as exc:
        raise ValueError(f"{path}: field 'set' or 'params': {exc}") from None
    seeds = tuple(check.integers(data.get("seeds", [0]), "seeds"))
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise check.error("seeds", list(seeds), "a non-empty list of distinct integers >= 0")
    stages = tuple(check.strings(data.get("stages", list(STAGES)), "stages", STAGES))
    if not stages:
        raise check.error("stages", [], f"a non-empty subset of {STAGES}")
    vary = check.string(data.get("vary", "pipeline"), "vary", ("pipeline", "twin"))

    axes = []
    table = check.mapping(data.get("axes", {}), "axes")
    for key, values in table.items():
        names = tuple(n.strip() for n in key.split("+"))
        field_name = f"axes.{key!r}"
        items = check.sequence(values, field_name)
        if not items:
            raise check.error(field_name, values, "a non-empty list of values")
        points = []
        for i, item in enumerate(items):
            point = tuple(item) if len(names) > 1 else (item,)
            if len(names) > 1 and (not isinstance(item, list) or len(item) != len(names)):
                raise check.error(f"{field_name}[{i}]", item, f"a list of {len(names)} values")
            try:
                with_values(base, dict(zip(names, point, strict=True)))
            except ParameterError as exc:
                raise ValueError(
                    f"{path}: field {field_name}[{i}] is {item!r}: {exc}; {check.remedy}"
                ) from None
            points.append(point)
        axes.append((names, tuple(points)))

    ident = check.mapping(data.get("identify", {}), "identify")
    for k in ident:
        if k not in ("quick",):
            raise check.error(f"identify.{k}", ident[k], "one of ('quick',)")
    identify = {"quick": ident.get("quick", False)}
    if not isinstance(identify["quick"], bool):
        raise check.error("identify.quick", identify["quick"], "true or false")

    est = check.mapping(data.get("estimator", {}), "estimator")
    allowed = (
        "hidden_units",
        "epochs",
        "data_minutes",
        "run_seconds",
        "held_out_runs",
        "window",
        "batch_size",
        "warmup",
        "lr",
    )
    for k in est:
        if k not in allowed:
            raise check.error(f"estimator.{k}", est[k], f"one of {allowed}")
    hidden = _listed(check, est, "hidden_units", 5, "estimator.hidden_units")
    epochs = _listed(check, est, "epochs", 5000, "estimator.epochs")
    minutes = _listed(check, est, "data_minutes", 20.0, "estimator.data_minutes")
    for i, h in enumerate(hidden):
        if not isinstance(h, int) or isinstance(h, bool) or not 1 <= h <= 256:
            raise check.error(f"estimator.hidden_units[{i}]", h, "an integer in [1, 256]")
    for i, e in enumerate(epochs):
        check.integer(e, f"estimator.epochs[{i}]", lo=1)
    for i, m in enumerate(minutes):
        check.number(m, f"estimator.data_minutes[{i}]", lo=0.0, hi=600.0, lo_open=True)
    estimator = {
        "run_seconds": float(
            check.number(est.get("run_seconds", 240.0), "estimator.run_seconds", lo=2.0, hi=3600.0)
        ),
        "held_out_runs": check.integer(
            est.get("held_out_runs", 2), "estimator.held_out_runs", lo=1
        ),
        "window": check.integer(est.get("window", 500), "estimator.window", lo=2),
        "batch_size": check.integer(est.get("batch_size", 60), "estimator.batch_size", lo=1),
        "warmup": check.integer(est.get("warmup", 50), "estimator.warmup", lo=0),
        "lr": float(check.number(est.get("lr", 1e-2), "estimator.lr", lo=0.0, lo_open=True)),
    }
    rate = base.sensor.rate
    run_samples = round(estimator["run_seconds"] * rate)
    if estimator["window"] > run_samples:
        raise check.error(
            "estimator.window",
            estimator["window"],
            f"at most run_seconds x sensor rate = {run_samples} samples",
        )
    if estimator["warmup"] >= estimator["window"]:
        raise check.error(
            "estimator.warmup", estimator["warmup"], f"< window = {estimator['window']}"
        )
    hypers = tuple(Hyper(h, e, float(m)) for h, e, m in itertools.product(hidden, epochs, minutes))
    bands = _bands(check, data.get("bands"), path)

    ev = check.mapping(data.get("evaluate", {}), "evaluate")
    for k in ev:
        if k not in ("schemes", "k_i", "bound", "reference"):
            raise check.error(
                f"evaluate.{k}", ev[k], "one of ('schemes', 'k_i', 'bound', 'reference')"
            )
    schemes = check.strings(
        ev.get("schemes", list(SCHEME_BANDS)), "evaluate.schemes", tuple(SCHEME_BANDS)
    )
    k_i = [
        float(check.number(v, f"evaluate.k_i[{i}]", lo=0.0, hi=1e3, lo_open=True))
        for i, v in enumerate(_listed(check, ev, "k_i", 4.0, "evaluate.k_i"))
    ]
    bound = float(check.number(ev.get("bound", 0.05), "evaluate.bound", lo=0.0, lo_open=True))
    evaluate = {"schemes": schemes, "k_i": k_i, "bound": bound}
    references: list[dict[str, Any]] = []
    reference_runs: list[tuple[tuple[str, ...], tuple[float, ...]]] = []
    for j, ref in enumerate(check.sequence(ev.get("reference", []), "evaluate.reference")):
        ref = dict(check.mapping(ref, f"evaluate.reference[{j}]"))
        f = f"evaluate.reference[{j}]"
        own_schemes = tuple(
            check.strings(ref.pop("schemes", schemes), f"{f}.schemes", tuple(SCHEME_BANDS))
        )
        own_k_i = tuple(
            float(check.number(v, f"{f}.k_i[{i}]", lo=0.0, hi=1e3, lo_open=True))
            for i, v in enumerate(_listed(check, ref, "k_i", k_i, f"{f}.k_i"))
        )
        ref.pop("k_i", None)
        if not own_schemes:
            raise check.error(f"{f}.schemes", [], "a non-empty list of schemes")
        expanded = _references(check, ref, j, rate)
        for r in expanded:
            if any(r["name"] == other["name"] for other in references):
                raise check.error(f"{f}.name", r["name"], "a name no other reference has")
        references += expanded
        reference_runs += [(own_schemes, own_k_i)] * len(expanded)
    if "evaluate" in stages and not references:
        raise check.error("evaluate.reference", [], "at least one [[evaluate.reference]] table")

    robustness = _robustness(check, data.get("robustness", {}), base, references, schemes)
    rep = check.mapping(data.get("report", {}), "report")
    report = {
        "kind": check.string(rep.get("kind", "table"), "report.kind", REPORTS),
        "scheme": check.string(
            rep.get("scheme", "multi_modal"), "report.scheme", tuple(SCHEME_BANDS)
        ),
    }
    cluster = check.mapping(data.get("cluster", {}), "cluster")
    for k in cluster:
        if k != "slurm":
            raise check.error(f"cluster.{k}", cluster[k], "one of ('slurm',)")
    slurm = slurm_options(check, check.mapping(cluster.get("slurm", {}), "cluster.slurm"))
    return Spec(
        path=str(path),
        name=name,
        profile=profile,
        params_path=params_path,
        sets=sets,
        seeds=seeds,
        stages=stages,
        vary=vary,
        axes=tuple(axes),
        identify=identify,
        estimator=estimator,
        hypers=hypers,
        bands=bands,
        evaluate=evaluate,
        references=tuple(references),
        reference_runs=tuple(reference_runs),
        robustness=robustness,
        report=report,
        slurm=slurm,
        quick=quick,
        raw=raw,
    )


def _bands(check: FileCheck, raw: Any, path: str | Path) -> Bands:
    """The spec's ``bands``: a bands table's path (relative to the spec, else to the repository's
    ``models/``), or its [[bands]] entries inline; absent, the paper's two. A band named as one of
    the paper's must be the paper's (it shares its data and networks)."""
    if raw is None:
        return PAPER_BANDS
    if isinstance(raw, str):
        found = Path(path).parent / raw
        found = found if found.exists() else MODELS_DIR / Path(raw).name
        table = load_bands(found)
    else:
        table = bands_from_entries(check.sequence(raw, "bands"), source=f"{path}: bands")
    for band in table:
        if band.name in PAPER_BANDS.names and band != PAPER_BANDS[band.name]:
            raise check.error(
                f"bands.{band.name}",
                band.to_dict(),
                f"the paper's band {band.name!r} as models/bands.toml defines it, or another name",
            )
    return table


def band_task_inputs(band: Band) -> dict[str, Any]:
    """What a data task's key holds of its band: the paper's by name, any other by definition."""
    if band.name in PAPER_BANDS.names:
        return {"band": band.name}
    return {"band": band.name, "band_def": {**band.to_dict(), "index": band.index}}


def scheme_bands(scheme: str, bands: Bands) -> tuple[str, ...]:
    """The train tasks (band names, "mixed", "frequency_aware") a scheme's closed loop needs."""
    if scheme == "multi_band":
        return bands.names
    return SCHEME_BANDS[scheme]


def _robustness(
    check: FileCheck,
    table: Any,
    base: SRMParams,
    references: list[dict[str, Any]],
    schemes: list[str],
) -> dict[str, Any]:
    """[robustness]: draws per seed, the schemes, one reference by name, k_i and the groups of
    relative spreads ({group: {"section.key": spread}}, srm.twin.profiles.perturb)."""
    from srm.twin.profiles import perturb

    rob = check.mapping(table, "robustness")
    if not rob:
        return {}
    allowed = ("draws", "schemes", "reference", "k_i", "groups")
    for k in rob:
        if k not in allowed:
            raise check.error(f"robustness.{k}", rob[k], f"one of {allowed}")
    names = [r["name"] for r in references]
    ref = check.string(rob.get("reference"), "robustness.reference", tuple(names))
    groups = {}
    for g, spreads in check.mapping(rob.get("groups", {}), "robustness.groups").items():
        spreads = dict(check.mapping(spreads, f"robustness.groups.{g}"))
        try:
            perturb(base, np.random.default_rng(0), spreads)
        except ParameterError as exc:
            raise ValueError(f"{check.path}: field 'robustness.groups.{g}': {exc}") from None
        groups[g] = {k: float(v) for k, v in spreads.items()}
    if not groups:
        raise check.error("robustness.groups", {}, "at least one group of spreads")
    return {
        "draws": check.integer(rob.get("draws", 4), "robustness.draws", lo=1),
        "schemes": check.strings(
            rob.get("schemes", schemes), "robustness.schemes", tuple(SCHEME_BANDS)
        ),
        "reference": references[names.index(ref)],
        "k_i": float(check.number(rob.get("k_i", 4.0), "robustness.k_i", lo=0.0, lo_open=True)),
        "groups": groups,
    }


def perturbed_twin(twin: SRMParams, group: str, spreads: Mapping[str, float], seed: int, draw: int):
    """Draw ``draw`` of ``group`` around ``twin`` for ``seed``: the same wherever it runs."""
    from srm.twin.profiles import perturb

    rng = np.random.default_rng([seed, zlib.crc32(group.encode()), draw])
    return perturb(twin, rng, spreads)


def _references(check: FileCheck, ref: dict[str, Any], j: int, rate: float) -> list[dict]:
    """One [[evaluate.reference]] table -> one dict per closed-loop reference."""
    f = f"evaluate.reference[{j}]"
    family = check.string(ref.get("family"), f"{f}.family", FAMILIES)
    allowed = {
        "sine": ("family", "frequencies", "amplitude", "periods"),
        "step": ("family", "levels", "dwell"),
        "combined": ("family", "quick", *COMBINED_KEYS),
        "chirp": ("family", "f0", "f1", "duration", "amplitude"),
        "triangle": ("family", "frequencies", "amplitude", "periods"),
        "random": ("family", "f_lo", "f_hi", "rms", "duration", "seeds"),
        "blocks": ("family", "levels", "frequencies", "block", "amplitude"),
    }[family] + ("name", "schemes", "k_i")
    for k in ref:
        if k not in allowed:
            raise check.error(f"{f}.{k}", ref[k], f"for family {family!r} one of {allowed}")
    own = ref.get("name")
    if own is not None:
        check.string(own, f"{f}.name")
    out = _family_references(check, ref, f, family, rate)
    if own is not None:
        if len(out) != 1:
            raise check.error(f"{f}.name", own, "no name: this table expands into several")
        out[0]["name"] = own
    return out


def _family_references(
    check: FileCheck, ref: dict[str, Any], f: str, family: str, rate: float
) -> list[dict]:
    if family in ("chirp", "triangle", "random", "blocks"):
        return _suite_references(check, ref, f, family, rate)
    if family == "sine":
        freqs = check.numbers(
            ref.get("frequencies"), f"{f}.frequencies", lo=0.0, hi=rate / 2, lo_open=True
        )
        if not freqs:
            raise check.error(f"{f}.frequencies", freqs, "a non-empty list")
        amp = check.number(
            ref.get("amplitude", 0.4), f"{f}.amplitude", lo=0.0, hi=1.5, lo_open=True
        )
        periods = check.integer(ref.get("periods", 3), f"{f}.periods", lo=1)
        out = []
        for hz in freqs:
            n = max(periods, math.ceil(MIN_REFERENCE_S * hz))  # whole periods, >= 10 s
            out.append(
                {
                    "family": "sine",
                    "frequency_hz": float(hz),
                    "amplitude": float(amp),
                    "periods": n,
                    "name": f"sine {hz:g} Hz",
                }
            )
        return out
    if family == "step":
        levels = check.numbers(ref.get("levels", [0.4, -0.3, 0.0]), f"{f}.levels", lo=-1.5, hi=1.5)
        dwell = check.number(ref.get("dwell", 6.0), f"{f}.dwell", lo=1.0, hi=600.0)
        if len(levels) * dwell < MIN_REFERENCE_S:
            raise check.error(f"{f}.dwell", dwell, f"levels x dwell >= {MIN_REFERENCE_S} s")
        return [{"family": "step", "levels": levels, "dwell": float(dwell), "name": "steps"}]
    q = ref.get("quick", False)
    if not isinstance(q, bool):
        raise check.error(f"{f}.quick", q, "true or false")
    over: dict[str, Any] = {}
    for k in COMBINED_KEYS:
        if k not in ref:
            continue
        if k in ("step_levels", "sine_frequencies"):
            over[k] = check.numbers(ref[k], f"{f}.{k}", lo=-1.5 if k == "step_levels" else 0.0)
        elif k == "sine_periods":
            over[k] = check.integer(ref[k], f"{f}.{k}", lo=1)
        else:
            over[k] = float(check.number(ref[k], f"{f}.{k}", lo=0.0, lo_open=True))
    if over:
        try:
            _combined_config(q, over, rate)
        except ValueError as exc:
            raise ValueError(f"{check.path}: field {f!r}: {exc}; {check.remedy}") from None
    name = "combined" + (" (quick)" if q else "") + (" (custom)" if over else "")
    return [{"family": "combined", "quick": q, **over, "name": name}]


def _suite_references(
    check: FileCheck, ref: dict[str, Any], f: str, family: str, rate: float
) -> list[dict]:
    """The evaluation suite's families (control.references generators), parameters recorded."""
    nyq = rate / 2
    amp = float(
        check.number(ref.get("amplitude", 0.4), f"{f}.amplitude", lo=0.0, hi=1.5, lo_open=True)
    )
    if family == "chirp":
        f0 = float(check.number(ref.get("f0"), f"{f}.f0", lo=0.0, hi=nyq, lo_open=True))
        f1 = float(check.number(ref.get("f1"), f"{f}.f1", lo=0.0, hi=nyq, lo_open=True))
        dur = float(
            check.number(ref.get("duration", 60.0), f"{f}.duration", lo=MIN_REFERENCE_S, hi=3600.0)
        )
        return [
            {
                "family": "chirp",
                "f0": f0,
                "f1": f1,
                "duration": dur,
                "amplitude": amp,
                "name": f"chirp {f0:g}-{f1:g} Hz",
            }
        ]
    if family == "triangle":
        freqs = check.numbers(
            ref.get("frequencies"), f"{f}.frequencies", lo=0.0, hi=nyq, lo_open=True
        )
        if not freqs:
            raise check.error(f"{f}.frequencies", freqs, "a non-empty list")
        periods = check.integer(ref.get("periods", 3), f"{f}.periods", lo=1)
        return [
            {
                "family": "triangle",
                "frequency_hz": float(hz),
                "amplitude": amp,
                "periods": max(periods, math.ceil(MIN_REFERENCE_S * hz)),
                "name": f"triangle {hz:g} Hz",
            }
            for hz in freqs
        ]
    if family == "random":
        lo = float(check.number(ref.get("f_lo"), f"{f}.f_lo", lo=0.0, hi=nyq, lo_open=True))
        hi = float(check.number(ref.get("f_hi"), f"{f}.f_hi", lo=lo, hi=nyq))
        rms = float(check.number(ref.get("rms", 0.25), f"{f}.rms", lo=0.0, hi=1.0, lo_open=True))
        dur = float(
            check.number(ref.get("duration", 60.0), f"{f}.duration", lo=MIN_REFERENCE_S, hi=3600.0)
        )
        seeds = check.integers(ref.get("seeds", [0]), f"{f}.seeds")
        if not seeds:
            raise check.error(f"{f}.seeds", seeds, "a non-empty list of generator seeds")
        out = []
        for sd in seeds:
            r = {
                "family": "random",
                "f_lo": lo,
                "f_hi": hi,
                "rms": rms,
                "duration": dur,
                "seed": int(sd),
                "name": f"random {lo:g}-{hi:g} Hz #{sd}",
            }
            try:
                make_reference(r, rate)
            except ValueError as exc:
                raise ValueError(f"{check.path}: field {f!r}: {exc}; {check.remedy}") from None
            out.append(r)
        return out
    levels = check.numbers(ref.get("levels"), f"{f}.levels", lo=-1.5, hi=1.5)
    freqs = check.numbers(ref.get("frequencies"), f"{f}.frequencies", lo=0.0, hi=nyq, lo_open=True)
    if not levels or len(freqs) != len(levels):
        raise check.error(f"{f}.frequencies", freqs, f"one frequency per level ({len(levels)})")
    block = float(check.number(ref.get("block", 8.0), f"{f}.block", lo=1.0, hi=600.0))
    return [
        {
            "family": "blocks",
            "levels": levels,
            "frequencies": freqs,
            "block": block,
            "amplitude": amp,
            "name": "blocks",
        }
    ]


def _combined_config(quick: bool, over: Mapping[str, Any], rate: float) -> Any:
    """srm track's combined test trajectory (its --quick one: 3 steps of 6 s, 3 periods at
    1/6 Hz; see ``TrackConfig.reference``) with ``over``'s fields."""
    import dataclasses

    from srm.control.references import CombinedConfig

    base = (
        CombinedConfig(
            step_levels=(0.4, -0.3, 0.0), dwell=6.0, sine_frequencies=(1.0 / 6.0,), sine_periods=3
        )
        if quick
        else CombinedConfig()
    )
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in over.items()}
    return dataclasses.replace(base, **fields)


def slurm_options(check: FileCheck, table: dict[str, Any]) -> dict[str, Any]:
    """The ``[cluster.slurm]`` table, checked key by key: SLURMCluster's keyword arguments, and
    ``jobs`` (how many jobs to scale to, default 1)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key == "jobs":
            out[key] = check.integer(value, "cluster.slurm.jobs", lo=1)
            continue
        if key not in SLURM_KEYS:
            raise check.error(f"cluster.slurm.{key}", value, f"one of {(*SLURM_KEYS, 'jobs')}")
        want = SLURM_KEYS[key]
        if want is int:
            out[key] = check.integer(value, f"cluster.slurm.{key}", lo=1)
        elif want is list:
            out[key] = check.strings(value, f"cluster.slurm.{key}")
        else:
            out[key] = check.string(value, f"cluster.slurm.{key}")
    return out


# ------------------------------------------------------------------------------------------------
# The task graph


@dataclass(frozen=True)
class Task:
    key: str
    kind: str
    inputs: dict[str, Any]  # what the key is the digest of (with kind, upstream and the format)
    deps: tuple[str, ...]  # upstream keys, in the order the task reads them
    payload: dict[str, Any]  # what a worker needs beyond the inputs (full parameter tables)
    labels: dict[str, Any]  # the row's descriptive columns

    def to_dict(self) -> dict[str, Any]:
        return {
            "key": self.key,
            "kind": self.kind,
            "inputs": self.inputs,
            "deps": list(self.deps),
            "payload": self.payload,
            "labels": self.labels,
        }


def task_key(kind: str, inputs: Mapping[str, Any], deps: Iterable[str]) -> str:
    """sha256 of the canonical JSON of a task's inputs, its kind and its upstream keys."""
    return content_digest(
        {"format": TASK_FORMAT, "kind": kind, "inputs": dict(inputs), "upstream": list(deps)}
    )


class Graph:
    """Tasks by key, in insertion (= topological) order; equal inputs collapse into one task."""

    def __init__(self) -> None:
        self.tasks: dict[str, Task] = {}

    def add(
        self,
        kind: str,
        inputs: dict[str, Any],
        deps: tuple[str, ...] = (),
        payload: dict[str, Any] | None = None,
        labels: dict[str, Any] | None = None,
    ) -> str:
        inputs = json.loads(json.dumps(inputs))  # plain JSON: what the key is the digest of
        key = task_key(kind, inputs, deps)
        if key not in self.tasks:
            self.tasks[key] = Task(key, kind, inputs, deps, payload or {}, labels or {})
        return key

    def __len__(self) -> int:
        return len(self.tasks)


def _ptable(params: SRMParams) -> dict[str, Any]:
    return json.loads(json.dumps(to_dict(params)))


def build_graph(spec: Spec) -> Graph:
    """Every task of ``spec``, upstream first."""
    g = Graph()
    base = spec.base_params()
    est = spec.estimator
    for point in spec.conditions():
        twin = with_values(base, point)
        model = twin if spec.vary == "pipeline" else base
        shared = point if spec.vary == "pipeline" else {}
        for seed in spec.seeds:
            ident = g.add(
                "identify",
                {"params": model.digest(), "seed": seed, "quick": spec.identify["quick"]},
                payload={"params": _ptable(model)},
                labels={**shared, "seed": seed},
            )
            if "train" not in spec.stages and "evaluate" not in spec.stages:
                continue
            trains: dict[tuple[Hyper, str], str] = {}
            run_schemes = {
                *(x for r in spec.reference_runs for x in r[0]),
                *spec.robustness.get("schemes", ()),
            }
            wanted = {b for sc in run_schemes for b in scheme_bands(sc, spec.bands)}
            data_bands = [b for b in PAPER_BANDS if b.name in wanted or "mixed" in wanted]
            if run_schemes & set(TABLE_SCHEMES):  # the table's bands, a paper band once
                made = {b.name for b in data_bands}
                data_bands += [b for b in spec.bands if b.name not in made]
            for hyper in spec.hypers:
                datas: dict[str, str] = {}
                for band_def in data_bands:
                    band = band_def.name
                    n_train = max(1, round(hyper.data_minutes * 60.0 / est["run_seconds"]))
                    data_in = {
                        "params": model.digest(),
                        **band_task_inputs(band_def),
                        "seed": seed,
                        "n_runs": n_train + est["held_out_runs"],
                        "n_held_out": est["held_out_runs"],
                        "run_seconds": est["run_seconds"],
                    }
                    data = datas[band] = g.add(
                        "data",
                        data_in,
                        (ident,),
                        payload={"params": _ptable(model)},
                        labels={**shared, "seed": seed, "band": band, **hyper_data(hyper)},
                    )
                    train_in = {
                        "band": band,
                        "seed": seed,
                        "hidden_units": hyper.hidden_units,
                        "epochs": hyper.epochs,
                        **{k: est[k] for k in ("window", "batch_size", "warmup", "lr")},
                    }
                    if band not in wanted:
                        continue  # a band only pooled networks read: its data, no network
                    trains[hyper, band] = g.add(
                        "train",
                        train_in,
                        (data,),
                        labels={**shared, "seed": seed, "band": band, **hyper.label()},
                    )
                if "mixed" in wanted:
                    # the ablation: one network of the same size on both bands' runs together
                    trains[hyper, "mixed"] = g.add(
                        "train",
                        {**train_in, "band": "mixed"},
                        tuple(datas[b] for b in BANDS),
                        labels={**shared, "seed": seed, "band": "mixed", **hyper.label()},
                    )
                if "frequency_aware" in wanted:
                    # one network that reads f_ref, on every band of the table's runs together
                    edges = spec.bands.edges
                    trains[hyper, "frequency_aware"] = g.add(
                        "train",
                        {
                            **train_in,
                            "band": "frequency_aware",
                            "f_threshold": float(edges[0]) if edges.size else W_L,
                        },
                        tuple(datas[b] for b in spec.bands.names),
                        labels={
                            **shared,
                            "seed": seed,
                            "band": "frequency_aware",
                            **hyper.label(),
                        },
                    )
            if "evaluate" not in spec.stages:
                continue
            for ref, (ref_schemes, ref_k_i) in zip(
                spec.references, spec.reference_runs, strict=True
            ):
                for scheme in ref_schemes:
                    for k_i in ref_k_i:
                        needs = scheme_bands(scheme, spec.bands)
                        hypers: tuple[Hyper | None, ...] = spec.hypers if needs else (None,)
                        for hp in hypers:
                            _add_evaluate(
                                g,
                                twin,
                                model,
                                ref,
                                scheme,
                                k_i,
                                seed,
                                hp,
                                ident,
                                trains,
                                point,
                                spec.bands,
                            )
            rob = spec.robustness
            for group, spreads in (rob or {}).get("groups", {}).items():
                for draw in range(rob["draws"]):
                    drawn = perturbed_twin(twin, group, spreads, seed, draw)
                    for scheme in rob["schemes"]:
                        for hp in spec.hypers if scheme_bands(scheme, spec.bands) else (None,):
                            _add_evaluate(
                                g,
                                drawn,
                                model,
                                rob["reference"],
                                scheme,
                                rob["k_i"],
                                seed,
                                hp,
                                ident,
                                trains,
                                {**point, "perturbation": group, "draw": draw},
                                spec.bands,
                            )
    return g


def _add_evaluate(
    g: Graph,
    twin: SRMParams,
    model: SRMParams,
    ref: dict[str, Any],
    scheme: str,
    k_i: float,
    seed: int,
    hp: Hyper | None,
    ident: str,
    trains: Mapping[tuple[Hyper, str], str],
    labels: Mapping[str, Any],
    bands: Bands = PAPER_BANDS,
) -> str:
    """One closed loop of ``scheme`` on ``twin`` with the estimators trained on ``model``."""
    needs = scheme_bands(scheme, bands)
    deps = (ident, *(trains[hp, b] for b in needs if hp))
    table = {}
    if scheme in TABLE_SCHEMES:  # the table's bands and edges are part of what the loop runs
        table = {"bands": list(needs), "edges": [float(e) for e in bands.edges]}
    return g.add(
        "evaluate",
        {
            "params": twin.digest(),
            "scheme": scheme,
            "k_i": k_i,
            "seed": seed,
            "reference": ref,
            "measurement": EVALUATE_FORMAT,
            **table,
        },
        deps,
        payload={"params": _ptable(twin), "model_params": _ptable(model)},
        labels={
            **labels,
            "seed": seed,
            "scheme": scheme,
            "k_i": k_i,
            "reference": ref["name"],
            "family": ref["family"],
            "frequency_hz": ref.get("frequency_hz"),
            **(hp.label() if hp is not None else {}),
        },
    )


def hyper_data(hyper: Hyper) -> dict[str, Any]:
    return {"data_minutes": hyper.data_minutes}


def simulate_graph(n: int, seconds: float, *, params: SRMParams | None = None) -> Graph:
    """``n`` open-loop runs of ``seconds`` of robot time (seeds 0..n-1): tiny independent tasks
    for smoke tests and ``srm bench``."""
    params = params or load_params()
    g = Graph()
    for seed in range(n):
        g.add(
            "simulate",
            {"params": params.digest(), "seed": seed, "seconds": seconds},
            payload={"params": _ptable(params)},
            labels={"seed": seed},
        )
    return g


# ------------------------------------------------------------------------------------------------
# Running one task (in a worker, or in-process: the same function)


class UpstreamFailed(RuntimeError):
    """An upstream task of this one failed: nothing was computed."""


def task_dir(out_dir: str | Path, key: str) -> Path:
    return Path(out_dir) / TASKS_DIR / key


def read_result(out_dir: str | Path, key: str) -> dict[str, Any] | None:
    """A task's sealed result.json, or None when it is missing, unreadable or not this task's."""
    path = task_dir(out_dir, key) / RESULT
    if not path.exists():
        return None
    try:
        body = FileCheck(path, "rerun the sweep").read_sealed()
    except ValueError:
        return None
    return body if body.get("key") == key else None


def _single_thread() -> None:
    import torch

    if torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def warm_worker() -> None:
    """Import what the tasks use (torch, MuJoCo, the pipeline), so that a worker's first task
    times its compute, not the imports; ``execute`` runs it on every worker first."""
    import srm.control.estimators
    import srm.experiments.identify
    import srm.experiments.track
    import srm.learn.train
    import srm.twin.twin  # noqa: F401

    _single_thread()


def _identify(task: Task, folder: Path, out: Path) -> dict[str, Any]:
    from srm.experiments import files
    from srm.experiments.identify import run_identification

    params = from_dict(task.payload["params"])
    run_identification(
        params, folder, quick=task.inputs["quick"], seed=task.inputs["seed"], progress=False
    )
    data = json.loads((folder / files.IDENTIFICATION).read_text())
    err = data["truth"]["errors"]
    return {
        "damping": data["damping"],
        "D_relative_error": err["D_relative"],
        "R_rms_error": err["R_rms_of_moment_range"],
        "M_max_error": err["M_max_relative"],
    }


def _data(task: Task, folder: Path, out: Path) -> dict[str, Any]:
    from srm.experiments import files
    from srm.experiments.train import EQ5_FORM, EQ5_WINDOW
    from srm.learn.dataset import generate_dataset, save_dataset

    params = from_dict(task.payload["params"])
    plant, centre = files.load_identification(task_dir(out, task.deps[0]), params)
    i = task.inputs
    band: str | Band = i["band"]
    if "band_def" in i:
        band = Band(**i["band_def"])  # Band.to_dict() and its index (band_task_inputs)
    ds = generate_dataset(
        params,
        plant,
        centre=centre,
        band=band,
        n_runs=i["n_runs"],
        n_held_out=i["n_held_out"],
        duration=i["run_seconds"],
        seed=i["seed"],
        eq5_form=EQ5_FORM,
        eq5_window=EQ5_WINDOW,
        workers=1,
        progress=False,
    )
    save_dataset(ds, folder / "data")
    rec = ds.reconstruction_report()
    return {
        "training_minutes": len(ds.train_runs) * ds.n_samples / ds.rate / 60.0,
        "nrmse_z_star_vs_z_true": rec["vs_z_true"],
    }


def _weights_digest(model: Any) -> str:
    h = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().numpy().tobytes())
    return h.hexdigest()


def _with_frequency(ds: Any, runs: tuple[int, ...], threshold: float) -> np.ndarray:
    """(x1, x2, f_ref) of a data set's runs: f_ref is the real-time detector's frequency of the
    excitation command, the signal that plays the reference in open loop."""
    from srm.control.multimodal import frequency_feature

    base = ds.features(("x1", "x2"), runs)
    f = np.stack(
        [frequency_feature(ds.command[r], rate=ds.rate, threshold=threshold) for r in runs]
    )
    return np.concatenate([base, f[..., None]], axis=-1)


def _train(task: Task, folder: Path, out: Path) -> dict[str, Any]:
    from srm.learn.dataset import load_dataset
    from srm.learn.estimator import EstimatorConfig, Normalisation, save_checkpoint
    from srm.learn.train import TrainConfig, evaluate, train_estimator

    i = task.inputs
    pooled = i["band"] in ("mixed", "frequency_aware")  # one network on every dep's runs
    sets = [
        load_dataset(task_dir(out, dep) / "data", band=None if pooled else i["band"])
        for dep in task.deps
    ]
    aware = i["band"] == "frequency_aware"
    features = ("x1", "x2", "f_ref") if aware else ("x1", "x2")
    config = EstimatorConfig(features=features, hidden_size=i["hidden_units"])
    train_cfg = TrainConfig(
        epochs=i["epochs"],
        batch_size=i["batch_size"],
        window=i["window"],
        warmup=i["warmup"],
        lr=i["lr"],
        seed=i["seed"],
        device="cpu",
        threads=1,
    )

    def feats_of(d: Any, runs: tuple[int, ...]) -> np.ndarray:
        if not aware:
            return d.features(config.features, runs)
        return _with_frequency(d, runs, i["f_threshold"])

    feats_train = np.concatenate([feats_of(d, d.train_runs) for d in sets])
    target = np.concatenate([d.z_star[list(d.train_runs)] for d in sets])
    if len(sets) == 1:
        norm = Normalisation.from_dict(sets[0].normalisation)
    else:  # z-scores over both bands' training runs, as Dataset does over one band's
        flat = feats_train.reshape(-1, len(config.features))
        std = flat.std(axis=0)
        norm = Normalisation(
            config.features, tuple(flat.mean(axis=0)), tuple(np.where(std > 0, std, 1.0))
        )
    res = train_estimator(
        feats_train,
        target,
        normalisation=norm,
        config=config,
        train=train_cfg,
        progress=False,
    )
    feats = np.concatenate([feats_of(d, d.held_out) for d in sets])
    z_true = np.concatenate([d.z_true[list(d.held_out)] for d in sets])
    z_rel = np.concatenate([d.z_true_rel[list(d.held_out)] for d in sets])
    ds = sets[0]
    losses = res.losses
    tail = max(1, len(losses) // 100)
    metrics = {
        "final_loss": float(np.mean(losses[-tail:])),
        "nrmse_vs_z_true": evaluate(res.model, feats, z_true, warmup=i["warmup"]),
        "nrmse_vs_z_true_rel": evaluate(res.model, feats, z_rel, warmup=i["warmup"]),
        "weights_sha256": _weights_digest(res.model),
    }
    save_checkpoint(
        folder / "estimator.pt",
        res.model,
        band=i["band"],
        train_config=train_cfg.to_dict(),
        metrics=metrics,
        params_digest=ds.params_digest,
    )
    return {**metrics, "_timing": {"train_wall_s": res.wall_time}}


def make_reference(ref: Mapping[str, Any], rate: float) -> Any:
    """The closed-loop reference of one spec reference (``_references``)."""
    from srm.control.references import (
        DEFAULT_BLEND,
        blocks_reference,
        chirp_reference,
        combined_reference,
        random_reference,
        sine_reference,
        step_reference,
        triangle_reference,
    )
    from srm.experiments.track import TrackConfig

    if ref["family"] == "sine":
        hz = ref["frequency_hz"]
        n = round(ref["periods"] / hz * rate)
        return sine_reference(
            ref["amplitude"], hz, duration=n / rate, rate=rate, fade_in=DEFAULT_BLEND
        )
    if ref["family"] == "step":
        return step_reference(ref["levels"], dwell=ref["dwell"], rate=rate)
    # Every reference is faded in over the steps' blend only: the score is against the command.
    if ref["family"] == "chirp":
        return chirp_reference(
            ref["amplitude"],
            ref["f0"],
            ref["f1"],
            duration=ref["duration"],
            rate=rate,
            fade_in=DEFAULT_BLEND,
        )
    if ref["family"] == "triangle":
        hz = ref["frequency_hz"]
        n = round(ref["periods"] / hz * rate)
        return triangle_reference(ref["amplitude"], hz, duration=n / rate, rate=rate)
    if ref["family"] == "random":
        return random_reference(
            ref["rms"],
            ref["f_lo"],
            ref["f_hi"],
            duration=ref["duration"],
            rate=rate,
            seed=ref["seed"],
            fade_in=DEFAULT_BLEND,
        )
    if ref["family"] == "blocks":
        return blocks_reference(
            ref["levels"],
            ref["frequencies"],
            block=ref["block"],
            amplitude=ref["amplitude"],
            rate=rate,
        )
    over = {k: ref[k] for k in COMBINED_KEYS if k in ref}
    if not over:
        return TrackConfig(control_rate=rate, quick=ref["quick"], seed=0).reference()
    return combined_reference(_combined_config(ref["quick"], over, rate), rate=rate)


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _evaluate(task: Task, folder: Path, out: Path) -> dict[str, Any]:
    from srm.control.estimators import Estimator, LearnedEstimator
    from srm.experiments import files
    from srm.experiments.track import run_scheme
    from srm.learn.estimator import StreamingEstimator, load_checkpoint

    i = task.inputs
    twin = from_dict(task.payload["params"])
    model = from_dict(task.payload["model_params"])
    plant, centre = files.load_identification(task_dir(out, task.deps[0]), model)
    estimators: dict[str, Estimator] = {}
    for band, dep in zip(i.get("bands", SCHEME_BANDS[i["scheme"]]), task.deps[1:], strict=True):
        ckpt = load_checkpoint(task_dir(out, dep) / "estimator.pt")
        estimators[band] = LearnedEstimator(StreamingEstimator(ckpt.model), name=band)
    reference = make_reference(i["reference"], twin.sensor.rate)
    result, _ = run_scheme(
        twin,
        plant,
        i["scheme"],
        i["k_i"],
        reference,
        estimators,
        seed=i["seed"],
        centre=centre,
        bands=tuple(i.get("bands", ())),
        edges=tuple(i.get("edges", ())),
    )
    metrics: dict[str, Any] = {
        "diverged": bool(result.diverged),
        "samples": int(result.t.size),
        "saturated_fraction": float(result.saturated_fraction),
    }
    # "rmse", "rmse_true_x1", "rmse_smoothed_reference", then each with "_SEGMENT"
    for seg in (None, *dict.fromkeys(s.name for s in reference.segments)):
        for name, value in result.scores(seg).items():
            col = name if seg is None else f"{name}_{seg}"
            metrics[col] = None if result.diverged else _finite(value)
    return metrics


def _simulate(task: Task, folder: Path, out: Path) -> dict[str, Any]:
    from srm.twin.twin import Twin

    i = task.inputs
    params = from_dict(task.payload["params"])
    twin = Twin(params, seed=i["seed"])
    rate = params.sensor.rate
    n = round(i["seconds"] * rate)
    x1 = np.empty(n)
    for k in range(n):
        x1[k] = twin.step(1.5 * math.sin(2 * math.pi * 0.3 * k / rate)).x1
    return {"x1_rms": float(np.sqrt(np.mean(x1**2))), "x1_last": float(x1[-1])}


RUNNERS: dict[str, Callable[[Task, Path, Path], dict[str, Any]]] = {
    "identify": _identify,
    "data": _data,
    "train": _train,
    "evaluate": _evaluate,
    "simulate": _simulate,
}


def run_task(task: dict[str, Any], out_dir: str, *upstream: dict[str, Any]) -> dict[str, Any]:
    """Compute one task into DIR/tasks/KEY/ and return its status ({"key", "status", ...}).

    ``upstream``: the statuses of the upstream tasks (Dask passes them in once they are done);
    when one failed, this task is recorded as failed too, with nothing computed. Never raises
    for a failure of the computation: it is written to DIR/tasks/KEY/error.json instead."""
    t = Task(**{**task, "deps": tuple(task["deps"])})
    out = Path(out_dir)
    folder = task_dir(out, t.key)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ERROR).unlink(missing_ok=True)
    warm_worker()
    t0 = time.perf_counter()
    log = io.StringIO()
    try:
        bad = [u["key"] for u in upstream if u.get("status") != "ok"]
        if bad:
            raise UpstreamFailed(f"upstream task(s) failed: {', '.join(k[:12] for k in bad)}")
        _single_thread()
        with contextlib.redirect_stdout(log):
            metrics = RUNNERS[t.kind](t, folder, out)
    except Exception as exc:
        atomic_write_json(
            folder / ERROR,
            {
                "key": t.key,
                "kind": t.kind,
                "error_type": type(exc).__name__,
                "error_message": str(exc),
                "traceback": traceback.format_exc(),
            },
        )
        return {
            "key": t.key,
            "status": "failed",
            "error_type": type(exc).__name__,
            "error_message": str(exc),
        }
    timing = {**metrics.pop("_timing", {}), "compute_s": time.perf_counter() - t0}
    if log.getvalue():
        atomic_write_text(folder / "log.txt", log.getvalue())
    atomic_write_json(
        folder / RESULT,
        seal_json(
            {
                "key": t.key,
                "kind": t.kind,
                "inputs": t.inputs,
                "upstream": list(t.deps),
                "metrics": metrics,
                "timing": {**timing, "pid": os.getpid()},
            }
        ),
    )
    return {"key": t.key, "status": "ok"}


# ------------------------------------------------------------------------------------------------
# Running a graph


def open_client(
    cluster: str = "local", *, workers: int | None = None, slurm: Mapping[str, Any] | None = None
) -> Any:
    """A ``distributed.Client`` on the named cluster (closing it closes a cluster it started)."""
    from distributed import Client, LocalCluster

    if cluster == "local":
        # The in-process scheduler's INFO lines (every worker's start and stop) would bury the
        # sweep's own output; warnings and errors still show.
        logging.getLogger("distributed").setLevel(logging.WARNING)
        n = workers or os.cpu_count() or 1
        lc = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=40,
        )
        client = Client(lc)
        client._srm_cluster = lc  # type: ignore[attr-defined]  # closed with the client
        return client
    if cluster.startswith("tcp://"):
        return Client(cluster)
    if cluster == "slurm":
        sc = slurm_cluster(slurm or {})
        sc.scale(jobs=(slurm or {}).get("jobs", 1))
        client = Client(sc)
        client._srm_cluster = sc  # type: ignore[attr-defined]
        return client
    raise ValueError(f"--cluster must be local, tcp://HOST:PORT or slurm, got {cluster!r}")


def slurm_cluster(options: Mapping[str, Any]) -> Any:
    """A ``dask_jobqueue.SLURMCluster`` with the spec's options (``slurm_options``); one
    single-threaded Dask worker per job process."""
    from dask_jobqueue import SLURMCluster

    kwargs = {k: v for k, v in options.items() if k != "jobs"}
    kwargs.setdefault("cores", 1)
    kwargs.setdefault("processes", kwargs["cores"])
    kwargs.setdefault("memory", "4GB")
    return SLURMCluster(**kwargs)


def close_client(client: Any) -> None:
    cluster = getattr(client, "_srm_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


@dataclass
class RunReport:
    """What one run of a graph did: the keys it computed, reused and that failed."""

    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0


def pending(graph: Graph, out_dir: str | Path) -> tuple[list[str], list[str]]:
    """(keys without a good result.json, keys with one), in graph order."""
    todo: list[str] = []
    done: list[str] = []
    for key in graph.tasks:
        (done if read_result(out_dir, key) is not None else todo).append(key)
    return todo, done


def execute(graph: Graph, out_dir: str | Path, client: Any, *, progress: bool = True) -> RunReport:
    """Submit every task without a result to ``client`` (upstream futures as arguments), and
    wait for them all; a progress bar over tasks with an ETA."""
    from distributed import as_completed
    from tqdm import tqdm

    t0 = time.perf_counter()
    out = str(Path(out_dir).resolve())
    todo, done = pending(graph, out)
    report = RunReport(reused=done)
    if todo:
        client.run(warm_worker)  # every worker imports in parallel, before the first task
    futures: dict[str, Any] = {}
    ok = {"status": "ok"}
    for key in todo:
        task = graph.tasks[key]
        ups = [futures[d] if d in futures else {**ok, "key": d} for d in task.deps]
        futures[key] = client.submit(
            run_task, task.to_dict(), out, *ups, key=f"{task.kind}-{key}", pure=False
        )
    with tqdm(total=len(todo), desc="sweep", unit="task", disable=not progress) as bar:
        for fut in as_completed(list(futures.values())):
            status = fut.result()
            (report.computed if status["status"] == "ok" else report.failed).append(status["key"])
            bar.set_postfix(failed=len(report.failed), refresh=False)
            bar.update()
    report.wall_s = time.perf_counter() - t0
    return report


def execute_inline(graph: Graph, out_dir: str | Path) -> RunReport:
    """The same tasks, in this process, one after the other (the reference for the cluster's
    results; no Dask)."""
    t0 = time.perf_counter()
    todo, done = pending(graph, out_dir)
    report = RunReport(reused=done)
    status: dict[str, dict[str, Any]] = {}
    for key in todo:
        task = graph.tasks[key]
        ups = [status.get(d, {"key": d, "status": "ok"}) for d in task.deps]
        status[key] = run_task(task.to_dict(), str(out_dir), *ups)
        (report.computed if status[key]["status"] == "ok" else report.failed).append(key)
    report.wall_s = time.perf_counter() - t0
    return report


# ------------------------------------------------------------------------------------------------
# Results: the table, sweep.md, the figures


def rows(graph: Graph, out_dir: str | Path) -> list[dict[str, Any]]:
    """One row per task: key, kind, status, labels, metrics (or error type and message)."""
    out = []
    for key, task in graph.tasks.items():
        row: dict[str, Any] = {"key": key, "kind": task.kind, **task.labels}
        res = read_result(out_dir, key)
        if res is not None:
            row["status"] = "ok"
            row |= {k: v for k, v in res["metrics"].items()}
            row |= {k: v for k, v in res["timing"].items() if k != "pid"}
        else:
            err_path = task_dir(out_dir, key) / ERROR
            row["status"] = "failed" if err_path.exists() else "missing"
            if err_path.exists():
                err = json.loads(err_path.read_text())
                row["error_type"], row["error_message"] = err["error_type"], err["error_message"]
        out.append(row)
    return out


def _column_type(values: list[Any]) -> Any:
    import pyarrow as pa  # type: ignore[import-untyped]

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def write_table(table_rows: list[dict[str, Any]], path: Path) -> Path:
    """DIR/results.parquet: one row per task, the union of every row's columns (null if absent)."""
    import pyarrow as pa
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    columns: dict[str, list[Any]] = {}
    for row in table_rows:
        for k in row:
            columns.setdefault(k, [])
    for row in table_rows:
        for k, col in columns.items():
            col.append(row.get(k))
    arrays = {}
    for k, col in columns.items():
        kind = _column_type(col)
        if kind == pa.string():
            col = [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in col]
        elif kind == pa.float64():
            col = [None if v is None else float(v) for v in col]
        arrays[k] = pa.array(col, type=kind)
    table = pa.table(arrays)
    return atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def read_table(path: str | Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    plt = _plt()
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    finally:
        plt.close(fig)


def _median(values: Iterable[float | None]) -> float:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(vals)) if vals else math.nan


def _evals(table_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in table_rows if r["kind"] == "evaluate" and r["status"] == "ok"]


def fig_rmse_by_scheme(table_rows: list[dict[str, Any]], path: Path) -> Path:
    """Every closed loop's RMSE, one column of points per scheme (any study)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    evals = _evals(table_rows)
    schemes = [s for s in SCHEME_BANDS if any(r["scheme"] == s for r in evals)]
    for i, s in enumerate(schemes):
        ys = [r["rmse"] for r in evals if r["scheme"] == s and r.get("rmse") is not None]
        ax.plot(np.full(len(ys), i) + np.linspace(-0.15, 0.15, len(ys)), ys, ".", alpha=0.6)
    ax.set_xticks(range(len(schemes)), schemes)
    ax.set_ylabel("tracking RMSE (rad)")
    ax.set_yscale("log")
    ax.set_title("every closed loop of the sweep (diverged runs left out)")
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    return _save(fig, path)


def tradeoff_summary(table_rows: list[dict[str, Any]], scheme: str, bound: float) -> dict:
    """Median RMSE per (hidden units, epochs, frequency), tracked bandwidth per (hidden, epochs,
    seed) (the highest sine frequency up to which every RMSE is below ``bound``; 0 when the
    lowest is not), training time (both bands' train wall time) and step RMSE."""
    evals = _evals(table_rows)
    train_s: dict[tuple[int, int, int], float] = {}
    for r in table_rows:
        if r["kind"] == "train" and r["status"] == "ok":
            k = (r["hidden_units"], r["epochs"], r["seed"])
            train_s[k] = train_s.get(k, 0.0) + r["train_wall_s"]
    sines = [r for r in evals if r["family"] == "sine"]
    freqs = sorted({r["frequency_hz"] for r in sines})
    curves: dict[tuple[int, int], list[float]] = {}
    combos = sorted({(r["hidden_units"], r["epochs"]) for r in sines if r["scheme"] == scheme})
    for h, e in combos:
        curves[h, e] = [
            _median(
                r["rmse"]
                for r in sines
                if r["scheme"] == scheme
                and r["hidden_units"] == h
                and r["epochs"] == e
                and r["frequency_hz"] == f
            )
            for f in freqs
        ]
    baseline = [
        _median(r["rmse"] for r in sines if r["scheme"] == "baseline" and r["frequency_hz"] == f)
        for f in freqs
    ]
    points = []
    for (h, e, seed), secs in sorted(train_s.items()):
        by_f = {
            r["frequency_hz"]: r["rmse"]
            for r in sines
            if r["scheme"] == scheme and (r["hidden_units"], r["epochs"], r["seed"]) == (h, e, seed)
        }
        if len(by_f) != len(freqs):
            continue
        bw = 0.0
        for f in freqs:
            v = by_f[f]
            if v is None or not v < bound:
                break
            bw = f
        steps = [
            r["rmse"]
            for r in evals
            if r["family"] == "step"
            and r["scheme"] == scheme
            and (r["hidden_units"], r["epochs"], r["seed"]) == (h, e, seed)
        ]
        points.append(
            {
                "hidden_units": h,
                "epochs": e,
                "seed": seed,
                "train_s": secs,
                "bandwidth_hz": bw,
                "step_rmse": steps[0] if steps else None,
            }
        )
    return {"freqs": freqs, "curves": curves, "baseline": baseline, "points": points}


def fig_tradeoff(summary_: dict[str, Any], out: Path, scheme: str, bound: float) -> list[Path]:
    plt = _plt()
    freqs, curves = summary_["freqs"], summary_["curves"]
    paths = []
    if freqs and curves:
        top = max(e for _, e in curves)
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for (h, e), ys in sorted(curves.items()):
            if e == top:
                ax.plot(freqs, ys, "o-", label=f"{h} hidden units")
        if any(math.isfinite(v) for v in summary_["baseline"]):
            ax.plot(freqs, summary_["baseline"], "k--", label="baseline (no estimator)")
        ax.axhline(bound, color="0.5", lw=0.8, ls=":", label=f"bound {bound:g} rad")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("reference frequency (Hz)")
        ax.set_ylabel("RMSE (rad), median over seeds")
        ax.set_title(f"{scheme}: RMSE against frequency, {top} epochs")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(_save(fig, out / "rmse_vs_frequency.png"))
    pts = summary_["points"]
    if pts:
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for h in sorted({p["hidden_units"] for p in pts}):
            sel = [p for p in pts if p["hidden_units"] == h]
            ax.scatter(
                [p["train_s"] for p in sel],
                [p["bandwidth_hz"] for p in sel],
                s=[12 + 4 * math.log2(p["epochs"]) ** 1.5 for p in sel],
                label=f"{h} hidden units",
                alpha=0.75,
            )
        ax.set_xscale("log")
        ax.set_xlabel("training time, both estimators (s, this machine)")
        ax.set_ylabel(f"tracked bandwidth (Hz): RMSE < {bound:g} rad")
        ax.set_title(f"{scheme}: bandwidth against training time (marker size: epochs)")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(_save(fig, out / "bandwidth_vs_training_time.png"))
    return paths


def conditions_summary(table_rows: list[dict[str, Any]], spec: Spec) -> list[dict[str, Any]]:
    """Per condition (point of the axes): the median RMSE (over seeds) of each scheme and the
    winner (lowest)."""
    evals = _evals(table_rows)
    names = [n for names, _ in spec.axes for n in names]
    out = []
    for point in spec.conditions():
        sel = [r for r in evals if all(r.get(n) == v for n, v in point.items())]
        med = {
            s: _median(r["rmse"] for r in sel if r["scheme"] == s) for s in spec.evaluate["schemes"]
        }
        finite = {s: v for s, v in med.items() if math.isfinite(v)}
        winner = min(finite, key=finite.__getitem__) if finite else None
        out.append({**{n: point.get(n) for n in names}, "rmse": med, "winner": winner})
    return out


def fig_conditions(summary_: list[dict[str, Any]], spec: Spec, path: Path) -> Path | None:
    """The map: winner per condition, the first axis across, the second up, one panel per value
    of the rest."""
    plt = _plt()
    if len(spec.axes) < 2:
        return None
    (xn, xv), (yn, yv) = spec.axes[0], spec.axes[1]
    rest = spec.axes[2:]
    panels = list(itertools.product(*(v for _, v in rest))) or [()]
    schemes = list(spec.evaluate["schemes"])
    colours = {s: plt.get_cmap("tab10")(i) for i, s in enumerate(schemes)}
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.0), squeeze=False)
    for ax, pv in zip(axes[0], panels, strict=True):
        fixed: dict[str, Any] = {}
        for (names, _), vals in zip(rest, pv, strict=True):
            fixed.update(zip(names, vals, strict=True))
        for i, xval in enumerate(xv):
            for j, yval in enumerate(yv):
                want = {**dict(zip(xn, xval, strict=True)), **dict(zip(yn, yval, strict=True))}
                want.update(fixed)
                cell = next(
                    (c for c in summary_ if all(c.get(n) == v for n, v in want.items())), None
                )
                win = cell["winner"] if cell else None
                ax.add_patch(
                    plt.Rectangle((i - 0.5, j - 0.5), 1, 1, color=colours.get(win, "0.85"), ec="w")
                )
                if cell and win:
                    ax.text(i, j, f"{cell['rmse'][win]:.3f}", ha="center", va="center", fontsize=7)
        ax.set_xlim(-0.5, len(xv) - 0.5)
        ax.set_ylim(-0.5, len(yv) - 0.5)
        ax.set_xticks(range(len(xv)), [",".join(f"{v:g}" for v in x) for x in xv], fontsize=7)
        ax.set_yticks(range(len(yv)), [",".join(f"{v:g}" for v in y) for y in yv], fontsize=7)
        ax.set_xlabel("+".join(xn), fontsize=8)
        ax.set_ylabel("+".join(yn), fontsize=8)
        title = "\n".join(
            f"{name.partition('.')[2]} = {v:g}"
            for (n, _), vals in zip(rest, pv, strict=True)
            for name, v in zip(n, vals, strict=True)
        )
        ax.set_title(title, fontsize=8)
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours[s]) for s in schemes]
    fig.legend(handles, schemes, loc="lower center", ncol=len(schemes), fontsize=8)
    fig.suptitle("which scheme wins where (lowest median RMSE, value in rad)", fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    return _save(fig, path)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def write_report(spec: Spec, graph: Graph, out_dir: Path, run: RunReport) -> list[Path]:
    """results.parquet, sweep.md, the figures and sweep.json."""
    table_rows = rows(graph, out_dir)
    paths = [write_table(table_rows, out_dir / RESULTS_PARQUET)]
    figs = out_dir / "figures"
    figs.mkdir(exist_ok=True)
    kinds: dict[str, dict[str, int]] = {}
    for r in table_rows:
        kinds.setdefault(r["kind"], {"ok": 0, "failed": 0, "missing": 0})[r["status"]] += 1
    md = [
        f"# srm sweep: {spec.name}{' (quick)' if spec.quick else ''}",
        "",
        f"Spec `{spec.path}`, profile `{spec.profile}`, seeds {list(spec.seeds)}, axes vary the "
        + (
            "whole pipeline"
            if spec.vary == "pipeline"
            else "twin only (identification and estimators from the base twin)"
        )
        + f". {len(graph)} tasks: {len(run.computed)} computed in this run, {len(run.reused)} "
        f"reused, {len(run.failed)} failed; wall time {run.wall_s:.1f} s.",
        "",
        "| kind | ok | failed | missing |",
        "| --- | --- | --- | --- |",
        *(f"| {k} | {c['ok']} | {c['failed']} | {c['missing']} |" for k, c in kinds.items()),
        "",
    ]
    if _evals(table_rows):
        paths.append(fig_rmse_by_scheme(table_rows, figs / "rmse_by_scheme.png"))
    kind, scheme, bound = spec.report["kind"], spec.report["scheme"], spec.evaluate["bound"]
    if kind == "tradeoff":
        s = tradeoff_summary(table_rows, scheme, bound)
        paths += fig_tradeoff(s, figs, scheme, bound)
        md += [
            f"## {scheme}: tracked bandwidth (RMSE < {bound:g} rad) and training time",
            "",
            "| hidden units | epochs | seed | training s | bandwidth Hz | step RMSE rad |",
            "| --- | --- | --- | --- | --- | --- |",
            *(
                f"| {p['hidden_units']} | {p['epochs']} | {p['seed']} | {p['train_s']:.1f} | "
                f"{p['bandwidth_hz']:g} | {_fmt(p['step_rmse'])} |"
                for p in s["points"]
            ),
            "",
            "Median sine RMSE (rad) over seeds, per frequency (Hz): "
            + ", ".join(f"{f:g}" for f in s["freqs"]),
            "",
            *(
                f"- {h} units, {e} epochs: " + ", ".join(_fmt(v) for v in ys)
                for (h, e), ys in sorted(s["curves"].items())
            ),
            "- baseline: " + ", ".join(_fmt(v) for v in s["baseline"]),
            "",
        ]
    elif kind == "conditions":
        cells = conditions_summary(table_rows, spec)
        fig = fig_conditions(cells, spec, figs / "winner_map.png")
        if fig is not None:
            paths.append(fig)
        names = [n for ns, _ in spec.axes for n in ns]
        schemes = spec.evaluate["schemes"]
        md += [
            "## Which scheme wins where (median RMSE over seeds, rad)",
            "",
            "| " + " | ".join([*names, *schemes, "winner"]) + " |",
            "|" + " --- |" * (len(names) + len(schemes) + 1),
            *(
                "| "
                + " | ".join(
                    [
                        *(_fmt(c[n]) for n in names),
                        *(_fmt(c["rmse"][s]) for s in schemes),
                        c["winner"] or "-",
                    ]
                )
                + " |"
                for c in cells
            ),
            "",
        ]
    failures = [r for r in table_rows if r["status"] == "failed"]
    if failures:
        md += ["## Failed tasks", ""]
        md += [
            f"- {r['kind']} {r['key'][:12]}: {r['error_type']}: {r['error_message']}"
            for r in failures
        ]
        md.append("")
    md += ["Figures: " + ", ".join(f"`{p.relative_to(out_dir)}`" for p in paths[1:]), ""]
    paths.append(atomic_write_text(out_dir / SWEEP_MD, "\n".join(md)))
    paths.append(
        atomic_write_json(
            out_dir / SWEEP_JSON,
            {
                "spec": spec.raw,
                "quick": spec.quick,
                "tasks": len(graph),
                "computed": len(run.computed),
                "reused": len(run.reused),
                "failed": len(run.failed),
                "wall_s": run.wall_s,
            },
        )
    )
    return paths


def run_sweep(
    spec: Spec,
    out_dir: str | Path,
    *,
    cluster: str = "local",
    workers: int | None = None,
    client: Any = None,
    progress: bool = True,
    graph: Graph | None = None,
) -> RunReport:
    """Build the graph (or take ``graph``, ``build_graph(spec)`` made already), compute what is
    missing on the cluster (or on ``client``), write the table, sweep.md and the figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    graph = build_graph(spec) if graph is None else graph
    own = client is None
    if own:
        client = open_client(cluster, workers=workers, slurm=spec.slurm)
    try:
        todo, done = pending(graph, out)
        header(
            f"sweep {spec.name}: {len(graph)} tasks, {len(done)} done already, {len(todo)} to "
            f"compute on {len(client.scheduler_info()['workers'])} worker(s)"
        )
        report = execute(graph, out, client, progress=progress)
    finally:
        if own:
            close_client(client)
    with stage("sweep: results.parquet, sweep.md, figures"):
        write_report(spec, graph, out, report)
    return report


# ------------------------------------------------------------------------------------------------
# The command


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "spec", help="the sweep spec (TOML), e.g. experiments/studies/tradeoff.toml"
    )
    parser.add_argument("--out", required=True, help="output directory (created if missing)")
    parser.add_argument(
        "--quick", action="store_true", help="the spec's [quick] profile (small; for tests)"
    )
    parser.add_argument(
        "--cluster",
        default="local",
        help="local (default: a LocalCluster, one worker process per core), tcp://HOST:8786 (a "
        "running `dask scheduler`) or slurm (the spec's [cluster.slurm])",
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="local: worker processes (default: cores)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    spec = load_spec(args.spec, quick=args.quick)
    out = Path(args.out)
    before = snapshot(out)
    report = run_sweep(
        spec, out, cluster=args.cluster, workers=args.workers, progress=not args.no_progress
    )
    summary(
        "sweep",
        out,
        before,
        elapsed=time.perf_counter() - t0,
        headlines=[
            f"{len(report.computed)} task(s) computed, {len(report.reused)} reused, "
            f"{len(report.failed)} failed",
            f"table {out / RESULTS_PARQUET}, report {out / SWEEP_MD}",
        ],
    )
    return 1 if report.failed else 0
