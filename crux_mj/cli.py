"""The ``crux-mj`` command line.

Every user error (a :class:`~crux_mj.errors.CruxError` or a bad argument) becomes one
line on stderr and exit code 2, never a traceback; a failed run (MuJoCo unstable, or a
bug) is one line and exit code 1, with the traceback under ``-v``; Ctrl-C is 130. The commands import MuJoCo and the
engine only when they run, after :func:`crux_mj.environment.prepare` has set what
those read when they first load.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from collections.abc import Sequence
from dataclasses import replace

from . import __version__, environment
from .config import (
    DECOMPOSE_CANDIDATES,
    EPISODE_AGENTS,
    NOISE_PRESETS,
    ROLLOUT_SAMPLE,
    WORLD_MODELS,
    AgentConfig,
    ArenaConfig,
    RunConfig,
    TaskConfig,
    noise_preset,
)
from .errors import ConfigError, CruxError, SimulationUnstableError
from .study.backends import BACKENDS

EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130
#: What the exit codes mean, as every command's help says.
EXIT_CODES = (
    "exit codes: 0 done; 1 the run failed (e.g. MuJoCo became unstable, reported with the task and seed); "
    "2 bad input (one line on stderr); 130 interrupted (after the last finished task)"
)


#: The formula syntax, for ``--help`` (crux_mj.logic.formulas has the reference).
FORMULA_GRAMMAR = """formulas (LTLf over the objects the agent visits, read on finite traces of cells):
  atoms    A .. Z (the agent is at that object), true, false
  unary    !f (not), F f (eventually), G f (always)
  binary   f U g (until), f & g (and), f | g (or), f -> g (implies)
  binding  tightest first: ! F G, then U (right-assoc.), &, |, -> (right-assoc.); ( ) group
  idioms   A then B: F(A & F B);  A and B in any order: F A & F B;  never C: G !C
There is no Next (X): the tasks are stutter-invariant, so a trace can be read per cell change."""


class _Help(argparse.RawDescriptionHelpFormatter):
    """Help with the example kept as written, and every option's default where it has one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "%(default)" in text or "(default" in text or any(action.default is v for v in (None, False, argparse.SUPPRESS)):
            return text
        return text + " (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"crux-mj: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


#: Flags that override one field of the noise regime: (flag, field, help).
_NOISE_FLAGS = (
    ("--p-slip", "p_slip", "action slip probability"),
    ("--start-radius", "start_radius", "start perturbation L1 radius in cells"),
    ("--push-rate", "push_rate", "probability that an action is pushed"),
    ("--push-newtons", "push_newtons", "a push's force in newtons"),
    ("--gain-spread", "gain_spread", "servo gain drawn in [1 - s, 1 + s) times the nominal, per rollout"),
    ("--mass-spread", "mass_spread", "the agent's mass, likewise"),
    ("--damping-spread", "damping_spread", "the joints' damping, likewise"),
)


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--noise", default="moderate", choices=tuple(NOISE_PRESETS), help="noise regime")
    for flag, field_name, text in _NOISE_FLAGS:
        kind = int if field_name == "start_radius" else float
        p.add_argument(flag, type=kind, default=None, help=f"{text}; overrides the regime's")
    p.add_argument("--grid-size", type=int, default=ArenaConfig.grid_size, help="cells per side")
    p.add_argument("--objects", type=int, default=TaskConfig.n_objects, help="labelled objects")
    p.add_argument(
        "--horizon", type=int, default=None, help="episode horizon in actions (default 2 * (grid size - 1) * objects)"
    )
    p.add_argument(
        "--candidates",
        type=int,
        default=None,
        help=f"K, CRUX's cap on its candidates, decompositions included "
        f"(default {AgentConfig.max_candidates}; {DECOMPOSE_CANDIDATES} with --decompose or --search)",
    )
    p.add_argument("--rollouts", type=int, default=AgentConfig.rollouts, help="N, rollouts per candidate")
    p.add_argument("--delta", type=float, default=AgentConfig.delta, help="delta of Theorem 3's gap")
    p.add_argument("--world-model", default="mujoco", choices=WORLD_MODELS, help="where counterfactual rollouts run")
    p.add_argument("--threads", type=int, default=None, help="rollout threads (default: all cores)")
    p.add_argument(
        "--closed-loop",
        action="store_true",
        help="execute plans closed loop, re-planning from the physical cell (extension)",
    )
    p.add_argument(
        "--decompose",
        action="store_true",
        help="CRUX also weighs decompositions: other plans for the same task, e.g. localising in a corner first",
    )
    p.add_argument(
        "--search",
        action="store_true",
        help="CRUX also weighs searched plans: per meaning, the open-loop plans of highest exact success in the "
        "abstract model of the regime's slip and start noise",
    )
    p.add_argument("--search-width", type=int, default=AgentConfig.search_width, help="the plan search's beam width")
    p.add_argument(
        "--scoring",
        default="belief",
        choices=("belief", "oracle"),
        help="how CRUX scores rollouts: belief over the instruction's readings, or oracle: the true task, as the paper",
    )


def _add_backend_options(p: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--address``: where a study's tasks run (results do not depend on it)."""
    p.add_argument(
        "--backend",
        default="local",
        choices=BACKENDS,
        help="where tasks run: this process (default), or Ray workers, each on --workers threads (default 1)",
    )
    p.add_argument(
        "--address", default=None, help="with --backend ray: a running Ray cluster (default: start one on 127.0.0.1)"
    )


def run_config_from_args(args: argparse.Namespace) -> RunConfig:
    """Build and validate the run configuration from parsed options."""
    overrides = {f: getattr(args, flag[2:].replace("-", "_")) for flag, f, _ in _NOISE_FLAGS}
    noise = replace(noise_preset(args.noise), **{f: v for f, v in overrides.items() if v is not None})
    return RunConfig(
        arena=replace(ArenaConfig(), grid_size=args.grid_size),
        task=TaskConfig(n_objects=args.objects, horizon_actions=args.horizon),
        noise=noise,
        agent=AgentConfig(
            max_candidates=args.candidates
            if args.candidates is not None
            else DECOMPOSE_CANDIDATES
            if args.decompose or args.search
            else AgentConfig.max_candidates,
            rollouts=args.rollouts,
            delta=args.delta,
            closed_loop=args.closed_loop,
            scoring=args.scoring,
            decompose=args.decompose,
            search=args.search,
            search_width=args.search_width,
        ),
    )


def _simulating() -> None:
    """What every command that steps MuJoCo sets first: MuJoCo's unread profiling timers off."""
    from .rollouts.native import disable_mujoco_timers

    disable_mujoco_timers()


def _cmd_episode(args: argparse.Namespace) -> int:
    from .agents.episode import run_episode
    from .rollouts.models import make_world_model

    _simulating()
    cfg = run_config_from_args(args)
    if args.record is not None:
        from .io.files import check_output_file

        check_output_file(args.record, ".rrd", overwrite=args.force)
    elif args.render:
        raise ConfigError("--render draws camera frames into a recording; give --record PATH too")
    world_model = make_world_model(args.world_model, nthread=args.threads)
    try:
        result = run_episode(
            cfg,
            args.agent,
            args.seed,
            world_model,
            instruction=args.instruction,
            keep_paths=ROLLOUT_SAMPLE if args.record else 0,
            goal=_formula(args.goal, args.instruction),
            objects=_layout(args.layout),
            start=None if args.start is None else _rowcol(args.start, f"--start {args.start!r} is not ROW,COL"),
        )
    finally:
        world_model.close()
    if args.record:
        from .io.episode_recording import record_episode

        record_episode(result, args.record, rollout_sample=ROLLOUT_SAMPLE, render=args.render)
    summary = result.summary()
    source = result.goal_source
    if source.kind == "reading" and source.weight < 1.0 and not args.quiet:
        sys.stderr.write(
            f"crux-mj: note: the true goal {result.task.true_goal} is the instruction's heaviest reading, of weight "
            f"{source.weight:.3f}, not certain; give --goal FORMULA to say what you meant\n"
        )
    if args.record:
        summary["recording"] = str(args.record)
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        _print_episode(summary)
    return 0


def _formula(text: str | None, instruction: str | None):
    """``--goal``: a formula in the text syntax, for ``--instruction`` only."""
    if text is None:
        return None
    if instruction is None:
        raise ConfigError("--goal sets the true goal of --instruction; give --instruction too")
    from .logic.formulas import parse_formula

    return parse_formula(text)


def _cmd_interpret(args: argparse.Namespace) -> int:
    from .errors import UnsatisfiableTaskError
    from .language.reading import read_instruction
    from .language.tasks import pinned, sample_task
    from .logic.automata import compile_task
    from .logic.planner import plan
    from .world.seeding import STREAM_TASK, generator, root

    arena = replace(ArenaConfig(), grid_size=args.grid_size)
    task = sample_task(arena, TaskConfig(n_objects=args.objects), generator(root(args.seed), STREAM_TASK))  # episode's
    objects = pinned(task, _layout(args.layout)).objects
    candidates = []
    for r in read_instruction(args.instruction, [label for label, _ in objects]):
        try:
            length = plan(compile_task(r.goal, objects, arena.grid_size), task.start).length
        except UnsatisfiableTaskError:
            length = None
        candidates.append({"formula": str(r.goal), "weight": r.weight, "plan_length": length})
    out = {
        "instruction": args.instruction,
        "objects": {label: list(cell) for label, cell in objects},
        "candidates": candidates,
    }
    explained = None
    if args.explain:
        from .language.reading import explain_instruction

        explained = explain_instruction(args.instruction, [label for label, _ in objects])
        out["explanation"] = {"relations": [list(r) for r in explained.relations], "ignored": list(explained.ignored)}
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0
    for c in candidates:
        print(f"{c['weight']:.3f}  {c['formula']}   plan {c['plan_length']}")
    if explained is not None:
        for relation, words in explained.relations:
            print(f"  {relation:<28} <- {words!r}")
        print(f"  ignored: {', '.join(repr(w) for w in explained.ignored) or 'nothing'}")
    return 0


def _cmd_task(args: argparse.Namespace) -> int:
    from .errors import UnsatisfiableTaskError
    from .language.tasks import pinned, sample_task
    from .logic.automata import UNREACHABLE, compile_task, to_dot
    from .logic.formulas import parse_formula
    from .logic.planner import plan
    from .world.grid import cell_index
    from .world.seeding import STREAM_TASK, generator, root

    arena = replace(ArenaConfig(), grid_size=args.grid_size)
    sampled = sample_task(arena, TaskConfig(n_objects=args.objects), generator(root(args.seed), STREAM_TASK))
    task = pinned(sampled, _layout(args.layout), None if args.start is None else _rowcol(args.start, "--start is ROW,COL"))
    formula = parse_formula(args.formula)
    out = {"formula": str(formula), "objects": {label: list(cell) for label, cell in task.objects}, "start": list(task.start)}
    try:
        automaton = compile_task(formula, task.objects, arena.grid_size)
    except UnsatisfiableTaskError as exc:
        out.update(satisfiable=False, reason=str(exc))
    else:
        here = cell_index(task.start, arena.grid_size)
        reachable = int(automaton.dist[automaton.start(here), here]) < UNREACHABLE
        out.update(
            satisfiable=True,
            states=automaton.n_states,
            accepting=int(automaton.accepting.sum()),
            sinks=int(automaton.sink.sum()),
            met_from_start=reachable,
            shortest_plan=plan(automaton, task.start).length if reachable else None,
        )
        if args.dot:
            from .io.files import check_output_file, write_atomic

            write_atomic(check_output_file(args.dot, ".dot", overwrite=args.force), to_dot(automaton, task.objects))
            out["dot"] = str(args.dot)
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        for key, value in out.items():
            print(f"{key:>15}: {value}")
    return 0


def _layout(text: str | None):
    """``--layout 'A=1,4 B=1,1'``: objects at (row, col) cells (checked against the grid by ``pinned``)."""
    if text is None:
        return None
    objects = []
    for item in text.replace(";", " ").split():
        label, _, where = item.partition("=")
        objects.append((label, _rowcol(where, f"--layout item {item!r} is not LABEL=ROW,COL")))
    if not objects:
        raise ConfigError("--layout names no object; give LABEL=ROW,COL items, e.g. 'A=1,4 B=1,1'")
    return tuple(objects)


def _rowcol(text: str, message: str) -> tuple[int, int]:
    try:
        row, col = (int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(message) from None
    return row, col


def _print_episode(s: dict) -> None:
    print(f"instruction : {s['instruction']}")
    print(f"true goal   : {s['true_goal']}   agent: {s['agent']}   seed: {s['seed']}   scoring: {s['scoring'] or '-'}")
    for k, c in enumerate(s["candidates"]):
        est = "   -  " if c["score"] is None else f"{c['score']:.3f}"
        if c.get("abstract_value") is not None:
            est += f"  exact {c['abstract_value']:.3f}"
        mark = "*" if k == s["chosen"] else " "
        print(
            f" {mark} [{k}] {c['goal']:<20} {c['origin']:<10} plan {c['plan_length']:>2}  score {est}  N={c['rollouts']}"
        )
    if s["hoeffding_gap"] is not None:
        print(f"Theorem 3 gap (delta={s['delta']}): {s['hoeffding_gap']:.3f}")
    print(f"success     : {s['success']}")


def _plain(value) -> str:
    """A bench figure for reading: whole numbers from 1000 on, else four significant digits; lists and dicts item by item."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_plain(v) for v in value) + "]"
    if isinstance(value, dict):
        return ", ".join(f"{k} {_plain(v)}" for k, v in value.items())
    return str(value)


def _cmd_bench(args: argparse.Namespace) -> int:
    _simulating()
    if args.recording:
        from .study.recording_bench import RecordingBenchConfig, run_recording_bench

        rcfg = RecordingBenchConfig.smoke() if args.smoke else RecordingBenchConfig()
        figures = run_recording_bench(replace(rcfg, seed=args.seed))
    else:
        from .study.bench import BenchConfig, run_bench

        cfg = replace(BenchConfig.smoke(), seed=args.seed) if args.smoke else BenchConfig(seed=args.seed)
        figures = run_bench(cfg)
    if args.json:
        json.dump(figures, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        width = max(len(key) for key in figures)
        for key, value in figures.items():
            print(f"{key:>{width}}: {_plain(value)}")
    return 0


#: Study flags that set a config field, beside the common ones: (flag, field, help, default), per experiment.
#: The defaults are the experiment's own (tests/test_cli_hardening.py checks them against the config classes).
_STUDY_FLAGS = {
    "reproduce": (
        ("--selection-rollouts", "selection_rollouts", "N, CRUX's rollouts per candidate", 200),
        ("--eval-rollouts", "eval_rollouts", "M, fresh rollouts per task for robust success", 200),
        ("--candidates", "candidates", "K, CRUX's candidate cap", 8),
    ),
    "ambiguity": (),
    "robustness": (("--draws", "closed_draws", "closed-loop CRUX episodes per task and regime", 10),),
    "diagnose": (
        ("--eval-rollouts", "eval_rollouts", "M, fresh rollouts per task for robust success", 200),
        ("--assume-p-slip", "assume_p_slip", "the stated (wrong) prior's p_slip", 0.05),
    ),
}
#: Every study flag, for ``run FILE`` (checked against the file's experiment).
_ALL_STUDY_FLAGS = tuple(dict.fromkeys(f for flags in _STUDY_FLAGS.values() for f in flags))


def _cmd_study(args: argparse.Namespace) -> int:
    """``reproduce``, ``ambiguity``, ``robustness`` and ``run FILE``: a study of many tasks into a results folder."""
    from .study.experiments import experiment, load_config, read_experiment_file

    if args.command == "run":
        name, file_out, _ = read_experiment_file(args.file)
        path, out = args.file, args.out or file_out or name
    else:
        name, path, out = args.command, args.config, args.out
    cls, run = experiment(name)
    overrides = {field: getattr(args, field, None) for field in ("tasks", "seed", "world_model")}
    for flag, field, _, _ in _ALL_STUDY_FLAGS if args.command == "run" else _STUDY_FLAGS[name]:
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is not None and flag not in {f for f, *_ in _STUDY_FLAGS[name]}:
            raise ConfigError(f"{flag} is not a flag of the {name} experiment in {args.file}")
        overrides[field] = value
    overrides.update(_settings(args.set))
    cfg = load_config(cls, path, quick=args.quick, overrides=overrides)
    _simulating()
    if args.verbose:
        sys.stderr.write(f"crux-mj: {name} into {out}: {json.dumps(cfg.to_json())}\n")
    timing = run(
        cfg,
        out,
        resume=args.resume,
        force=args.force,
        workers=args.workers,
        progress=not (args.no_progress or args.quiet),
        backend=args.backend,
        address=args.address,
    )
    if not args.quiet:
        rate = timing.get("rollouts_per_s")
        rate_txt = f", {rate:,.0f} rollouts/s" if rate else ""
        sys.stderr.write(f"crux-mj: wrote {out} ({cfg.tasks} tasks) in {timing['wall_time_s']:.1f} s{rate_txt}\n")
    return 0


def _settings(items: list[str] | None) -> dict:
    """``--set KEY=VALUE``: values in TOML syntax (``3``, ``0.2``, ``[0.1, 0.2]``, ``{ p_slip = 0.1, start_radius = 2 }``),
    anything else a string."""
    import tomllib

    out = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set needs KEY=VALUE, got {item!r}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out[key.strip()] = value
    return out


def _cmd_view(args: argparse.Namespace) -> int:
    from .io.viewer import view

    return view(args.path)


def build_parser() -> argparse.ArgumentParser:
    """The full ``crux-mj`` parser."""
    parser = _Parser(
        prog="crux-mj",
        description="CRUX in MuJoCo: multi-hypothesis interpretation with counterfactual rollouts.",
        epilog=EXIT_CODES + "\n\nexample:\n  crux-mj reproduce --out results/",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"crux-mj {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    ep = _sub(
        sub, "episode", "run one episode of one agent", "crux-mj episode --agent crux --noise moderate --seed 7 --json"
    )
    ep.add_argument(
        "--agent",
        default="crux",
        choices=EPISODE_AGENTS,
        help="who decides: the paper's baseline or CRUX, or optimal: the abstract model's optimal closed-loop policy "
        "for the true task (M*_plan, the ceiling; slip and start noise only)",
    )
    ep.add_argument("--seed", type=int, default=0, help="fixes the task, the candidates and all noise")
    ep.add_argument("--record", default=None, help="write a Rerun .rrd recording here")
    ep.add_argument("--force", action="store_true", help="overwrite an existing recording")
    ep.add_argument(
        "--render", action="store_true", help="also log MuJoCo camera frames (offscreen, EGL on headless Linux)"
    )
    ep.add_argument("--json", action="store_true", help="print one JSON object")
    ep.add_argument(
        "--goal", default=None, help="the true goal of --instruction as a formula, e.g. 'F(A & F B) & G !C'"
    )
    ep.add_argument(
        "--instruction",
        default=None,
        help="use this instruction instead of the sampled one; without --goal its heaviest reading is the true goal",
    )
    ep.add_argument("--layout", default=None, help="objects at cells instead of the sampled ones, e.g. 'A=1,4 B=1,1 C=4,3'")
    ep.add_argument("--start", default=None, help="the nominal start cell ROW,COL instead of the sampled one, e.g. 0,0")
    _add_run_options(ep)
    ep.set_defaults(func=_cmd_episode)

    it = _sub(
        sub,
        "interpret",
        "the formulas an instruction may mean, with their weights",
        'crux-mj interpret "A and B, then C."',
    )
    it.add_argument("instruction", help='e.g. "visit A after B"')
    it.add_argument("--seed", type=int, default=0, help="the episode whose layout and start are used (default 0)")
    it.add_argument("--layout", default=None, help="objects at cells instead, e.g. 'A=1,4 B=1,1 C=4,3'")
    it.add_argument("--grid-size", type=int, default=ArenaConfig.grid_size, help="cells per side (default 6)")
    it.add_argument("--objects", type=int, default=TaskConfig.n_objects, help="labelled objects (default 3)")
    it.add_argument("--json", action="store_true", help="print one JSON object")
    it.add_argument(
        "--explain", action="store_true", help="also show which words made which relation, and which were ignored"
    )
    it.set_defaults(func=_cmd_interpret)

    tk = _sub(
        sub,
        "task",
        "a formula's task automaton on a layout: its size, and whether the task can be met",
        "crux-mj task 'F(A & F B) & G !C' --layout 'A=0,5 B=5,0 C=2,2' --dot task.dot",
    )
    tk.description += "\n\n" + FORMULA_GRAMMAR
    tk.add_argument("formula", help="an LTLf formula over the objects, e.g. 'F(A & F B) & G !C'")
    tk.add_argument("--seed", type=int, default=0, help="the episode whose layout and start are used")
    tk.add_argument("--layout", default=None, help="objects at cells instead, e.g. 'A=1,4 B=1,1 C=4,3'")
    tk.add_argument("--start", default=None, help="the start cell ROW,COL instead")
    tk.add_argument("--grid-size", type=int, default=ArenaConfig.grid_size, help="cells per side")
    tk.add_argument("--objects", type=int, default=TaskConfig.n_objects, help="labelled objects")
    tk.add_argument("--dot", default=None, help="also write the automaton as a Graphviz .dot file here")
    tk.add_argument("--force", action="store_true", help="overwrite an existing .dot file")
    tk.add_argument("--json", action="store_true", help="print one JSON object")
    tk.set_defaults(func=_cmd_task)

    for name, text, default, example in (
        ("reproduce", "reproduce the paper's Table 1, Table 2 and Figure 1", "500", "crux-mj reproduce --out results/"),
        (
            "ambiguity",
            "ambiguous instructions: the baseline against CRUX by oracle and by belief",
            "400",
            "crux-mj ambiguity --out amb/ --tasks 100",
        ),
        (
            "robustness",
            "decompositions, closed-loop CRUX and adaptive budgets against the baselines",
            "30",
            "crux-mj robustness --out rob/ --tasks 10 --draws 4",
        ),
        (
            "diagnose",
            "where agents fail: the four modules, their ideal versions, Theorems 1 and 2",
            "80",
            "crux-mj diagnose --out diag/ --quick",
        ),
        ("run", "run an experiment file (experiments/*.toml); flags override its values", None, None),
    ):
        if name == "run":
            st = _sub(sub, name, text, "crux-mj run experiments/robustness.toml --tasks 10 --out rob10/")
            st.add_argument("file", help="a TOML experiment file, e.g. experiments/reproduce.toml")
            st.add_argument("--out", default=None, help="results folder (default: the file's out)")
        else:
            st = _sub(sub, name, text, example)
            st.add_argument("--out", default=name if name != "reproduce" else "results", help="results folder")
            st.add_argument("--config", default=None, help="a TOML experiment file or a JSON object of config fields")
        st.add_argument("--quick", action="store_true", help="a small budget (smoke test)")
        st.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
        st.add_argument(
            "--force",
            action="store_true",
            help="replace the results in --out: its .json, .jsonl, .csv, .md, .png and .rrd files and episodes/ (nothing else)",
        )
        st.add_argument(
            "--workers", type=int, default=None, help="rollout threads; results do not depend on it (default: all cores)"
        )
        st.add_argument("--tasks", type=int, default=None, help="tasks" + (f" (default {default})" if default else ""))
        for flag, _, help_text, default_value in _ALL_STUDY_FLAGS if name == "run" else _STUDY_FLAGS[name]:
            shown = "the file's, else the experiment's" if name == "run" else default_value
            kind = float if isinstance(default_value, float) else int
            st.add_argument(flag, type=kind, default=None, help=f"{help_text} (default {shown})")
        st.add_argument("--seed", type=int, default=None, help="root seed (default 0)")
        st.add_argument("--world-model", default=None, choices=WORLD_MODELS, help="where rollouts run (default mujoco)")
        st.add_argument(
            "--set",
            action="append",
            metavar="KEY=VALUE",
            help="any config field, e.g. --set 'more={ p_slip = 0.25, start_radius = 3 }'",
        )
        st.add_argument("--no-progress", action="store_true", help="no progress bar")
        _add_backend_options(st)
        st.set_defaults(func=_cmd_study)

    vw = _sub(sub, "view", "open a .rrd recording in the Rerun viewer (or say how to)", "crux-mj view runs/ep7.rrd")
    vw.add_argument("path", help="a .rrd file written by crux-mj")
    vw.set_defaults(func=_cmd_view)

    bench = _sub(sub, "bench", "measure the rollout engine against MuJoCo's own speed", "crux-mj bench --json")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--smoke", action="store_true", help="a tiny workload (for tests): keys, not figures")
    bench.add_argument(
        "--recording", action="store_true", help="measure writing episode recordings instead (needs rerun-sdk)"
    )
    bench.add_argument("--seed", type=int, default=0)
    bench.set_defaults(func=_cmd_bench)
    return parser


def _sub(sub, name: str, text: str, example: str) -> argparse.ArgumentParser:
    """A command's parser: its help with an example and the exit codes, and ``-q`` / ``-v``."""
    p = sub.add_parser(
        name,
        help=text,
        description=text[0].upper() + text[1:] + ".",
        epilog=f"example:\n  {example}\n\n{EXIT_CODES}",
        formatter_class=_Help,
    )
    p.add_argument("-q", "--quiet", action="store_true", help="nothing on stderr but errors (no progress bar)")
    p.add_argument("-v", "--verbose", action="store_true", help="also the resolved configuration, and tracebacks")
    return p


#: Config fields whose command-line flag is not ``--`` and the field's name with dashes.
_FIELD_FLAGS = {
    "nthread": "--threads",
    "max_candidates": "--candidates",
    "horizon_actions": "--horizon",
    "n_objects": "--objects",
    "closed_draws": "--draws",
}


def _in_flags(message: str, args: argparse.Namespace) -> str:
    """An error message that begins with a config field's name, beginning with the flag that set it instead
    (``nthread must be ...`` becomes ``--threads must be ...``), where the user gave that flag."""
    name = message.split(" ", 1)[0]
    flag = _FIELD_FLAGS.get(name, "--" + name.replace("_", "-"))
    if getattr(args, flag[2:].replace("-", "_"), None) is not None and " " in message:
        return flag + " " + message.split(" ", 1)[1]
    return message


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``crux-mj`` console script; returns one of :data:`EXIT_CODES`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    environment.prepare(render=args.command == "episode" and args.render)
    try:
        return int(args.func(args))
    except CruxError as exc:
        sys.stderr.write(f"crux-mj: error: {_in_flags(str(exc), args)}\n")
        return EXIT_USAGE
    except SimulationUnstableError as exc:
        seed = f"seed {args.seed}: " if args.command == "episode" else ""
        sys.stderr.write(f"crux-mj: run failed: {seed}{exc}\n")
        return EXIT_FAILED
    except KeyboardInterrupt:
        sys.stderr.write("crux-mj: interrupted\n")
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `crux-mj episode --json | head`
        sys.stderr.close()
        return 0
    except Exception as exc:  # a bug, not the user's doing: one line, the traceback with -v
        if args.verbose:
            traceback.print_exc()
        sys.stderr.write(f"crux-mj: run failed: {type(exc).__name__}: {exc} (-v shows the traceback)\n")
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
