"""Every setting is written once: the command-line programs' settings in their dataclasses
(the YAML sets only Hydra's own), the physics group's defaults in ``SamplerConfig`` and
``Stages`` (``physics/all.yaml`` repeats none of them)."""

from __future__ import annotations

from dataclasses import fields

import pytest
import yaml
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from conftest import REPO

CONF = REPO / "conf"
#: program config -> (schema dataclass, overrides that fill its mandatory values)
PROGRAMS = {
    "restore": ("ruig.cli.restore:RestoreConfig", ["input=a", "output=b"]),
    "evaluate": ("ruig.cli.evaluate:EvaluateConfig", []),
    "generate": ("ruig.cli.generate:GenerateConfig", []),
    "export": ("ruig.cli.export:ExportConfig", ["ckpt_path=a", "output=b"]),
    "optics": ("ruig.cli.optics:OpticsConfig", []),
    "app": ("ruig.cli.webapp:AppConfig", []),
}


def _schema(spec: str):
    import importlib

    module, name = spec.split(":")
    return getattr(importlib.import_module(module), name)


def _compose(name: str, overrides: list[str]):
    with initialize_config_module(config_module="ruig.conf", version_base="1.3"):
        return compose(name, overrides=overrides)


def test_every_program_config_with_a_schema_is_listed_here():
    with_schema = {p.stem for p in CONF.glob("*.yaml")
                   if any(str(d).endswith("_schema") for d in yaml.safe_load(p.read_text()).get("defaults", []))}
    assert with_schema == set(PROGRAMS)


@pytest.mark.parametrize("name", sorted(PROGRAMS))
def test_program_yaml_sets_only_hydra_settings(name):
    spec, overrides = PROGRAMS[name]
    keys = set(yaml.safe_load((CONF / f"{name}.yaml").read_text()))
    assert keys <= {"defaults", "hydra"}, f"conf/{name}.yaml repeats settings of its schema: {sorted(keys)}"
    schema = _schema(spec)  # importing the program stores its schema
    # the program's config holds exactly its schema's settings (nothing from the YAML beside them)
    assert set(_compose(name, overrides)) == {f.name for f in fields(schema)}


def test_program_settings_are_typed():
    from hydra.errors import ConfigCompositionException
    from omegaconf.errors import ValidationError

    with pytest.raises(ConfigCompositionException, match="tile=big") as err:
        _compose("restore", ["input=a", "output=b", "tile=big"])
    assert isinstance(err.value.__cause__, ValidationError)


def test_physics_configs_start_from_the_sampler_defaults():
    from ruig.data.sampling import SamplerConfig, physics_defaults
    from ruig.lit.train import sampler_config

    assert set(yaml.safe_load((CONF / "physics" / "all.yaml").read_text())) == {"defaults"}
    known = {f.name for f in fields(SamplerConfig)} | {"stages"}
    for path in sorted((CONF / "physics").glob("*.yaml")):
        extra = set(yaml.safe_load(path.read_text()) or {}) - known - {"defaults"}
        assert not extra, f"{path.name}: keys that are no sampled parameter: {sorted(extra)}"
    cfg = _compose("train", [])  # physics: all
    assert OmegaConf.to_container(cfg.physics) == physics_defaults()
    assert sampler_config(cfg.physics) == SamplerConfig()
    ocean = _compose("train", ["physics=ocean", "physics.depth_m=[2,3]"])
    assert sampler_config(ocean.physics) == SamplerConfig(water_types=("I", "IA", "IB", "II", "III"), depth_m=(2, 3))
    assert physics_defaults()["stages"]["decode_srgb"] is True and physics_defaults()["depth_m"] == [1.0, 15.0]
