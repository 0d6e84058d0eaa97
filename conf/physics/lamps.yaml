# Beyond the paper: some scenes lit also by a lamp at the camera (an ROV's or a diver's video
# light; ruig.render.functional.lamp_lit). Its light crosses the range twice, falls off with
# the range's square and is not tinted by the water above; the daylight keeps the rest. With
# probability lamp_prob a sample is lit by it, with a share drawn from lamp_share of the light.
defaults:
  - realistic
  - _self_
lamp_share: [0.3, 1.0]
lamp_prob: 0.3
stages:
  artificial_light: true
