"""Start-up of the processes: a robot imports only what its role needs.

A robot process (``trustpatrol robot``, ``python -m trustpatrol.agents``) that gets its scenario from the
authority and builds its world and core must not import networkx or scipy (a third of a second and more
of CPU per robot); checked in a fresh interpreter, since this one has imported everything already.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.e2e

#: What a robot does before it plays, short of the bus: the command line, the process module, the
#: scenario as a Welcome carries it (JSON), the world and the core, for every strategy.
ROBOT_START = textwrap.dedent("""
    import json, sys
    import msgspec
    from trustpatrol.cli import build_parser
    build_parser().parse_args(["robot", "--id", "r3", "--router", "tcp/127.0.0.1:9"])
    import trustpatrol.agents.process
    from trustpatrol.agents.core.robot_core import RobotCore
    from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
    from trustpatrol.common.model.strategy import STRATEGY_NAMES
    from trustpatrol.common.model.world import build_world
    from trustpatrol.common.wire.reliable import RetryPolicy
    base = load_scenario(default_scenario_path())
    built = []
    for strategy in STRATEGY_NAMES:
        sent = msgspec.json.encode(override(base, {"strategy": strategy}, source="test"))
        scenario = msgspec.json.decode(sent, type=Scenario)
        world = build_world(scenario)
        core = RobotCore("r3", world.graph, world.partition, scenario, world=world,
                         retry=RetryPolicy.for_time_scale(scenario.time_scale).lasting(scenario.duration_s))
        built.append(len(world.partition.blocks[core.node_id]))
    print(json.dumps({"built": built, "modules": sorted(m for m in sys.modules)}))
""")


def test_a_robot_imports_neither_networkx_nor_scipy():
    proc = subprocess.run([sys.executable, "-c", ROBOT_START], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.splitlines()[-1])
    assert len(report["built"]) >= 7 and all(n > 0 for n in report["built"])  # every strategy got its nodes
    heavy = [m for m in report["modules"] if m.split(".")[0] in ("networkx", "scipy")]
    assert heavy == [], f"a robot imported {heavy[:5]} ..."
    assert "trustpatrol.authority.core.authority_core" not in report["modules"]

