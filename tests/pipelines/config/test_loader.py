from pathlib import Path

import pytest

from pipelines.config.loader import changed_keys, config_hash, iter_keys, load_pipeline, parse_override
from pipelines.config.schema import PipelineConfig
from pipelines.errors import ConfigError

PRESETS = Path(__file__).resolve().parents[3] / "pipelines"


@pytest.mark.parametrize("preset", ["quickstart.toml", "paper.toml", "builtin.toml"])
def test_presets_load(preset: str) -> None:
    cfg = load_pipeline(PRESETS / preset)
    assert isinstance(cfg, PipelineConfig)
    assert cfg.meshes.sources


def test_paper_preset_has_the_paper_scale() -> None:
    cfg = load_pipeline("paper")
    assert (cfg.views.views_per_mesh, cfg.views.points_per_cloud, cfg.evaluate.resolution) == (200, 1000, 512)
    assert [s.split for s in cfg.meshes.sources] == ["auto", "test"]


def test_builtin_preset_takes_every_builtin_mesh_at_scale() -> None:
    cfg = load_pipeline("builtin")
    assert [(s.path, s.limit, s.split) for s in cfg.meshes.sources] == [
        ("random_urdfs", 0, "auto"),
        ("named", 0, "test"),
    ]
    assert (cfg.views.views_per_mesh, cfg.grasps.grasps_per_mesh, cfg.train.geometry_cache) == (
        100,
        20,
        "auto",
    )


def test_overrides_are_parsed_as_toml_and_typed() -> None:
    cfg = load_pipeline(
        "quickstart",
        [
            "views.views_per_mesh=7",
            "views.noise=gaussian",
            "run.seed=3",
            "train.pointsdf.epochs=2",
            'meshes.sources=[{kind="dir", path="/data/ycb", split="test"}]',
        ],
    )
    assert cfg.views.views_per_mesh == 7 and cfg.views.noise == "gaussian" and cfg.run.seed == 3
    assert cfg.train.pointsdf.epochs == 2
    assert cfg.meshes.sources[0].kind == "dir" and cfg.meshes.sources[0].split == "test"


def test_unknown_key_names_the_nearest_valid_key() -> None:
    with pytest.raises(
        ConfigError, match=r"unknown key 'views.view_per_mesh'; did you mean 'views.views_per_mesh'"
    ):
        load_pipeline("quickstart", ["views.view_per_mesh=3"])
    with pytest.raises(
        ConfigError, match=r"'meshes.sources\[0\].limt'; did you mean 'meshes.sources\[0\].limit'"
    ):
        load_pipeline("quickstart", ['meshes.sources=[{kind="builtin", limt=3}]'])


def test_wrong_type_names_key_expected_type_and_value() -> None:
    with pytest.raises(ConfigError, match=r"views.views_per_mesh: expected int, got 'many' \(str\)"):
        load_pipeline("quickstart", ["views.views_per_mesh=many"])
    with pytest.raises(ConfigError, match=r"meshes.sources\[0\].kind: expected one of 'builtin' \| 'dir'"):
        load_pipeline("quickstart", ['meshes.sources=[{kind="web"}]'])
    with pytest.raises(ConfigError, match="fractions must be >= 0 and sum to 1"):
        load_pipeline("quickstart", ["meshes.split.train=0.9"])
    with pytest.raises(ConfigError, match=r"meshes.split.train: expected a finite float, got nan"):
        load_pipeline("quickstart", ["meshes.split={train=nan, val=0.5, test=0.5}"])
    with pytest.raises(ConfigError, match=r"train.pointsdf.epochs: must be positive"):
        load_pipeline("quickstart", ["train.pointsdf.epochs=-1"])
    with pytest.raises(ConfigError, match=r"train.local_neighbours: from 0 to views.points_per_cloud"):
        load_pipeline("quickstart", ["train.local_neighbours=1001"])
    with pytest.raises(ConfigError, match=r"^views.points_per_cloud: must be positive, got 0$"):
        load_pipeline("quickstart", ["views.points_per_cloud=0"])  # named itself, not a key checked by it
    with pytest.raises(ConfigError, match=r"train.sdf_clamp: must be >= 0, got -0.1"):
        load_pipeline("quickstart", ["train.sdf_clamp=-0.1"])
    with pytest.raises(ConfigError, match=r"views.train_distance: \[\] or \[near, far\]"):
        load_pipeline("quickstart", ["views.train_distance=[3.0, 2.0]"])
    with pytest.raises(ConfigError, match=r"train.val_iou_views: must be >= 1, got 0"):
        load_pipeline("quickstart", ["train.val_iou_views=0"])
    with pytest.raises(ConfigError, match=r"train.voxelcnn.ema: must be in \[0, 1\), got 1.0"):
        load_pipeline("quickstart", ["train.voxelcnn.ema=1.0"])
    with pytest.raises(ConfigError, match=r"train.pointsdf.members: only the grasp nets can be ensembles"):
        load_pipeline("quickstart", ["train.pointsdf.members=3"])
    with pytest.raises(ConfigError, match=r"train.cloud_keep: must be in \(0, 1\], got 0.0"):
        load_pipeline("quickstart", ["train.cloud_keep=0.0"])


def test_malformed_or_missing_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[views\nviews_per_mesh = 3")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_pipeline(bad)
    with pytest.raises(ConfigError, match="pipeline file not found"):
        load_pipeline(tmp_path / "nope.toml")


def test_hash_names_the_config_and_changed_keys_are_listed() -> None:
    a, b = load_pipeline("quickstart"), load_pipeline("quickstart")
    assert config_hash(a) == config_hash(b)
    c = load_pipeline("quickstart", ["views.views_per_mesh=5", "run.seed=9"])
    assert config_hash(c) != config_hash(a)
    assert changed_keys(a, c) == ["run.seed", "views.views_per_mesh"]


def test_every_key_has_a_doc() -> None:
    keys = iter_keys()
    assert {
        "run.seed",
        "meshes.sources",
        "meshes.max_faces",
        "views.noise",
        "grasps.grasps_per_mesh",
        "train.pointsdf.epochs",
        "evaluate.resolution",
    } <= {k for k, *_ in keys}
    assert all(doc for *_, doc in keys), [k for k, *_, doc in keys if not doc]


def test_partial_tables_keep_their_section_defaults() -> None:
    cfg = load_pipeline("quickstart", ["train.grasp_voxelcnn_fixed.epochs=7"])
    fixed = cfg.train.grasp_voxelcnn_fixed
    assert (fixed.epochs, fixed.batch_size) == (7, 16)  # the override, and the preset's own key
    assert fixed.lr == 1e-3  # a key neither sets: the section's default, not the generic one
    assert (cfg.train.voxelcnn.lr, cfg.train.voxelcnn.batch_size) == (1e-4, 16)


def test_bare_string_override() -> None:
    assert parse_override("views.noise=none") == (["views", "noise"], "none")
    with pytest.raises(ConfigError):
        parse_override("views.noise")
