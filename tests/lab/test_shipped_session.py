"""Issue 26: the shipped session file ``scenarios/session.yaml`` is the paper's protocol on the
default scenario, loadable as it is (a new user's first dry run needs no file of their own)."""

from cowlift_drake.lab.protocol import load_protocol
from cowlift_drake.lab.session import draw_order, protocol_steps
from cowlift_drake.modes import MODE_NAMES
from cowlift_drake.paths import DEFAULT_SCENARIO
from tests.lab.session_helpers import ROOT


def test_shipped_session_file_is_the_papers_protocol():
    p = load_protocol(ROOT / "scenarios" / "session.yaml")
    assert p.scenario.resolve() == DEFAULT_SCENARIO.resolve()
    assert (p.rest_s, p.transports_per_mode, p.transport) == (120.0, 3, 1)
    assert set(p.modes) == set(MODE_NAMES) and p.confirm and p.questionnaire == "terminal"
    assert p.out.resolve() == (ROOT / "sessions").resolve()
    steps = [s.id for s in protocol_steps(p, draw_order(p, "P01"))]
    assert steps[:2] == ["rest", "teaching"] and steps[-1] == "ranking"
    assert len(steps) == 2 + 4 * (3 + 1) + 1
