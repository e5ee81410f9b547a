"""The plan's JSON contract: what ``reform plan --json`` prints and ``--out`` writes, and its text summary."""

from __future__ import annotations


def plan_document(scn, plan, seed) -> dict:
    """Plan.to_json() plus where it came from: the object ``--json`` prints."""
    doc = {
        "scenario": scn.name,
        "source": scn.source,
        "size": list(scn.size),
        "resolution": scn.resolution,
        "robot_radius": scn.robot_radius,
        "n_robots": scn.n_robots,
        "n_targets": scn.n_targets,
        "seed": seed,
    }
    doc.update(plan.to_json())
    curved = sum(1 for a in plan.assignment if a.curved)
    doc["curved_paths"] = curved
    doc["straight_paths"] = len(plan.assignment) - curved
    return doc


def summary(doc: dict) -> str:
    """The plan document as the few lines ``reform plan`` prints without ``--json``."""
    spare = doc["n_robots"] - doc["n_targets"]
    lines = [
        f"scenario  {doc['scenario']}  ({doc['size'][0]:g} m x {doc['size'][1]:g} m, "
        f"{doc['resolution']:g} m cells, robot radius {doc['robot_radius']:g} m)",
        f"method    {doc['method']}  objective {doc['objective']}"
        + (f"  seed {doc['seed']}" if doc["seed"] is not None else ""),
        f"robots    {doc['n_robots']}  targets {doc['n_targets']}  spare {spare}",
        f"planning  {doc['planning_seconds']:.4f} s",
        f"length    total {doc['total_length']:.2f} m  mean {doc['mean_length']:.2f} m  "
        f"longest {doc['longest_length']:.2f} m",
        f"paths     {doc['straight_paths']} straight  {doc['curved_paths']} curved",
    ]
    return "\n".join(lines)
