"""`formation plan`: compute and show the arrangement for one conversion (refused if it leaves
`--fence`)."""

from __future__ import annotations

import argparse
import json

from gcs.options import add_conversion_options, add_scene_options, formation_and_start
from gcs.output.tables import format_table
from gcs.planning.fenced import plan_problem
from gcs.planning.plan import Plan, plan_conversion
from protocol.errors import InputError
from vehicle_sim.fence import load_fence
from vehicle_sim.options import add_fence_option, add_origin_option


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("plan", help="compute the arrangement for a formation")
    add_scene_options(parser)
    add_conversion_options(parser)
    add_fence_option(parser)
    add_origin_option(parser)
    parser.add_argument("--json", action="store_true", help="print the plan as JSON")
    parser.add_argument("--plot", metavar="PNG", help="draw start points, slots and assignment")
    return parser


def run(args: argparse.Namespace) -> int:
    formation, start = formation_and_start(args)
    plan = plan_conversion(
        start, formation, args.mode, args.center, args.leader, args.d0, args.tree
    )
    if args.fence is not None:
        problem = plan_problem(load_fence(args.fence, args.origin), start, plan)
        if problem is not None:
            raise InputError(f"the plan leaves the fence: {problem}")
    print(json.dumps(plan_to_json(plan, start), indent=2) if args.json else describe(plan, start))
    if args.plot:
        from gcs.output.plots import plot_plan

        plot_plan(start, plan, args.plot)
    return 0


def plan_to_json(plan: Plan, start) -> dict:
    """The plan as plain JSON-ready data."""
    phases = []
    for phase in plan.phases:
        entry = {"name": phase.name, "kind": phase.kind, "estimated_cost": phase.estimated_cost}
        entry["goals"] = phase.goals.tolist()
        if phase.arrangement is not None:
            entry["slots"] = phase.arrangement.slots.tolist()
            entry["leader"] = phase.arrangement.leader
            if phase.arrangement.leader is not None:
                entry["tree"] = phase.tree
            center = phase.arrangement.center
            entry["center"] = None if center is None else center.tolist()
        if phase.translation is not None:
            entry["translation"] = phase.translation.tolist()
        phases.append(entry)
    return {
        "formation": plan.formation.name,
        "mode": plan.mode,
        "vehicles": len(start),
        "start": start.tolist(),
        "estimated_cost": plan.estimated_cost,
        "phases": phases,
    }


def describe(plan: Plan, start) -> str:
    """The plan as tables: one per phase, then the total."""
    parts = []
    before = start
    for phase in plan.phases:
        rows = []
        for i, (a, b) in enumerate(zip(before, phase.goals, strict=True)):
            slot = "-" if phase.arrangement is None else int(phase.arrangement.slots[i])
            cost = float(((a - b) ** 2).sum())
            rows.append([i, float(a[0]), float(a[1]), slot, float(b[0]), float(b[1]), cost])
        headers = ["robot", "x", "y", "slot", "goal x", "goal y", "cost"]
        parts.append(f"phase: {phase.name}{_target(phase)}")
        parts.append(format_table(headers, rows))
        parts.append(f"estimated cost: {phase.estimated_cost:.6g}\n")
        before = phase.goals
    parts.append(f"total estimated cost: {plan.estimated_cost:.6g}")
    return "\n".join(parts)


def _target(phase) -> str:
    arrangement = phase.arrangement
    if arrangement is None:
        return f"  translation {phase.translation.round(3).tolist()}"
    if arrangement.leader is not None:
        return f"  leader: robot {arrangement.leader}, {phase.tree} tree"
    return f"  center: {arrangement.center.round(3).tolist()}"
