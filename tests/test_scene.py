"""Scenes: every shipped scene parses; each kind of mistake gets a one-line error naming the
field and the allowed range (and the nearest valid key for a typo)."""

import pytest

from granular.scene import SCENES_DIR, SceneError, load_scene, load_scene_text

from conftest import make_scene, scene_text


@pytest.mark.parametrize("path", sorted(SCENES_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenes_parse(path):
    scene = load_scene(str(path))
    assert scene.name == path.stem
    assert scene.system.box_length >= 4


def test_defaults_and_resolved():
    scene = make_scene()
    assert scene.engine.kind == "edmd" and scene.engine.arch == "cpu"
    assert scene.collision.friction is None and scene.collision.tc is None
    resolved = scene.resolved()
    assert resolved["system"]["n"] == 300 and resolved["derived"]["box_length"] == pytest.approx(scene.system.box_length)
    assert scene.snapshots is None and scene.render is None


@pytest.mark.parametrize("overrides,message", [
    (["collision.normal_restitution=1.5"], "collision.normal_restitution = 1.5 is out of range: allowed 0 <= value <= 1"),
    (["collision.normal_restitution=-0.1"], "collision.normal_restitution = -0.1 is out of range"),
    (["collision.tangential_restitution=1.2"], "collision.tangential_restitution = 1.2 is out of range: allowed -1 <= value <= 1"),
    (["system.packing_fraction=0.7"], "system.packing_fraction = 0.7 is out of range: allowed 0 < value <= 0.5"),
    (["system.n=2.5"], "system.n must be an integer"),
    (["collision.normal_restitutoin=0.5"], "[collision] unknown key 'normal_restitutoin'; did you mean 'normal_restitution'?"),
    (["colision.tc=1e-4"], "unknown section 'colision'; did you mean 'collision'?"),
    (["engine.kind=fast"], "engine.kind = 'fast' is not allowed: one of 'edmd', 'stepped'"),
    (["engine.precision=f32"], "only for engine.kind = 'stepped'"),
    (["system.n=10"], "system.n = 10 is too small"),
    (["collision.friction=0"], "collision.friction = 0.0 is out of range: allowed 0 < value"),
    (["initial.temperature_translational=0"], "initial.temperature_translational = 0.0 is out of range"),
    (["oops"], "expected section.key=value"),
])
def test_bad_values_name_the_field(overrides, message):
    with pytest.raises(SceneError) as err:
        make_scene(overrides=overrides)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_required_and_no_stop():
    with pytest.raises(SceneError, match=r"collision.normal_restitution is required \(0 <= value <= 1\)"):
        load_scene_text(scene_text().replace("normal_restitution = 0.9", ""), "t")
    with pytest.raises(SceneError, match="at least one of until_time"):
        load_scene_text(scene_text(until=""), "t")
    with pytest.raises(SceneError, match="can never be reached"):
        make_scene(e=1.0, beta=1.0, until="until_temperature_ratio = 0.5")


def test_not_toml_and_unknown_scene():
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene_text("[system\nn = 3", "t")
    with pytest.raises(SceneError, match="did you mean 'fig1'"):
        load_scene("fig11")


def test_set_overrides_are_typed():
    scene = make_scene(overrides=["collision.tc=1e-4", "engine.kind=stepped", "engine.rule=mutual"])
    assert scene.collision.tc == 1e-4 and scene.engine.kind == "stepped" and scene.engine.rule == "mutual"
    assert scene.overrides == ("collision.tc=1e-4", "engine.kind=stepped", "engine.rule=mutual")


def test_parsing_a_scene_imports_no_taichi_kernels():
    import subprocess
    import sys
    code = ("import sys; from granular.scene import load_scene; load_scene('cooling_movie'); "
            "print(any(m.startswith('taichi') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_a_start_that_cannot_be_packed_is_a_scene_error():
    with pytest.raises(SceneError, match=r"system.n = 300 cannot start without overlaps at system.packing_fraction = 0.5.*500"):
        make_scene(n=300, phi=0.5)
    assert make_scene(n=500, phi=0.5).system.n == 500


@pytest.mark.parametrize("body, line, words", [
    ("[system]\nn = 200\npacking_fraction = 0.1\n[collision]\nnormal_restitution = 1.5\n", 5,
     "normal_restitution"),
    ("[system]\nn = 200\npackin_fraction = 0.1\n", 3, "packing_fraction"),
    ("[system]\nn = 200\n[sistem]\nn = 3\n", 3, "sistem"),
    ("[system]\nn = = 200\n", 2, "TOML"),
])
def test_an_error_in_a_scene_file_names_the_file_and_the_line(tmp_path, body, line, words):
    from granular.scene import load_scene

    path = tmp_path / "mine.toml"
    path.write_text(body)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    text = str(err.value)
    assert text.startswith(f"{path}") and f"line {line}" in text and words in text, text


def test_an_error_from_an_override_names_no_line_of_the_file(tmp_path):
    from granular.scene import load_scene

    path = tmp_path / "mine.toml"
    path.write_text(scene_text(200, 0.1, 0.9, 0.0))
    with pytest.raises(SceneError) as err:
        load_scene(path, ["collision.normal_restitution=1.5"])
    assert "line" not in str(err.value) and "normal_restitution" in str(err.value)
