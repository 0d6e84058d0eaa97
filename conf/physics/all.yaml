# Rendering physics and camera stages: every sampled parameter at the sampler's default, all
# 10 Jerlov types. The keys, their defaults and what they mean are written once, in
# ruig.data.sampling.SamplerConfig and ruig.render.Stages (physics_defaults stores them as
# physics/sampler_defaults); `ruig-train --cfg job` prints them. The other physics configs
# start from this one and set what they change.
defaults:
  - sampler_defaults
  - _self_
