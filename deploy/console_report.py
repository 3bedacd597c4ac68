"""A short human summary of a finished run (what ``trustpatrol run`` and ``make demo`` print)."""

from __future__ import annotations

from typing import Any


def human_summary(summary: dict[str, Any]) -> list[str]:
    """Who became untrusted when, which nodes moved, max refresh per robot and for the team."""
    wall = summary.get("wall_s")
    took = f" in {wall:.1f} wall s" if wall is not None else ""  # unknown for processes started by hand
    lines = [f"strategy {summary['strategy']}, seed {summary.get('seed')}, "
             f"{summary.get('duration_s') or 0:.0f} sim s{took} ({summary.get('driver')} driver)"]
    events = summary.get("transitions", [])
    if events:
        for e in events:
            state = "trusted again" if e["to_trusted"] else "UNTRUSTED"
            lines.append(f"  t={e['t']:7.1f} s  {e['robot']} became {state} (tau {e['tau']:.2f}, "
                         f"gamma {e['gamma']:.2f})")
    else:
        lines.append("  no robot changed trust")
    for r in summary.get("reassignments", []):
        lines.append(f"  t={r['t']:7.1f} s  node {r['node']} moved {r['from']} -> {r['to']} ({r['reason']})")
    lines.append("  robot  pid      nodes            max refresh  avg refresh  tau   trusted")
    for rid, info in summary["robots"].items():
        poor = " (poor performer)" if info.get("poor_performer") else ""
        max_r = info.get("max_refresh_s")
        avg_r = info.get("avg_refresh_s")
        lines.append(f"  {rid:<6} {info.get('pid') or '-':<8} {str(info['nodes']):<16} "
                     f"{_s(max_r):>10}   {_s(avg_r):>10}  {info['tau']:.2f}  {info['trusted']}{poor}")
    lines.append(f"  team: max refresh over the run {_s(summary['max_refresh_s'])}, running max M_k^R "
                 f"{_s(summary.get('running_max_mean_s'))} on average (sampled every patrol period)")
    m = summary["messages"]
    lines.append(f"  messages: {m['published']} published, {m['received']} received, {m['malformed']} malformed")
    return lines


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f} s"
