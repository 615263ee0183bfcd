"""``pinmpc mpc``: the closed loop's animation draws the world of its collision constraint."""

from pinmpc.cli import main


def test_the_html_draws_the_scene_and_the_collision_primitives(tmp_path, capsys, moving_scene, check_world_drawing):
    html = tmp_path / "loop.html"
    code = main(["mpc", "rest-to-rest", "--robot", "ur5", "--solver", "ipopt", "--max-iter", "3", "--duration", "0.1",
                 "--scene", moving_scene, "--no-self-collision", "--no-progress", "--html", str(html)])
    assert code in (0, 1) and f"wrote {html}" in capsys.readouterr().out  # 3 iterations a step may fail: it is drawn
    check_world_drawing(html)
