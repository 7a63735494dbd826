"""The narrow-passage test scene (``tests/data/narrow_passage.dmd.yaml``: a point robot, an xyz
sphere, behind a wall with a 0.2 m window at x = 0), shared by the planning tests and
``benchmarks/bitrrt_vs_ompl.py``."""

from pathlib import Path

from cowlift_drake.planning.ompl_setup import checker_from_directives

DATA = Path(__file__).resolve().parents[1] / "data"


def narrow_passage_checker():
    """A ``SceneGraphCollisionChecker`` of the scene (edge step 5 mm)."""
    return checker_from_directives(
        DATA / "narrow_passage.dmd.yaml",
        robot_model_names=["xyz_sphere"],
        package_paths={"cowlift_test_data": DATA},
        edge_step_size=0.005,
    )
