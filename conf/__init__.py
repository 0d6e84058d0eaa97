"""RUIG's Hydra configs (``pkg://ruig.conf``; ``conf/`` in the source tree). Importing this
package, which Hydra does before it composes a config from it, also stores the one config
written in code: ``physics/sampler_defaults``, the sampler's and the render stages' defaults
(:func:`ruig.data.sampling.physics_defaults`), which ``physics/all.yaml`` and every other
physics config start from."""

from hydra.core.config_store import ConfigStore

from ruig.data.sampling import physics_defaults

ConfigStore.instance().store(group="physics", name="sampler_defaults", node=physics_defaults())
