# ruig-optics: wideband coefficients of the revised model.
# Example: ruig-optics water_types=[I,III,9C] depth_m=5 range_m=5 plot=true
defaults:
  - optics_schema
  - override hydra/job_logging: stdout   # no log file left in the working folder
  - _self_

water_types: all        # all | ocean | coastal | one type | a list such as [I,III,9C]
depth_m: 5.0            # vertical depth of the scene below the surface (m)
range_m: 5.0            # camera-object range along the line of sight (m)
camera: nikon_d90       # nikon_d90 | canon_5d_mark_ii | nikon_d5100 | nikon_5100_npl
kd_source: jerlov1976   # jerlov1976 | austin_petzold1986
plot: false             # also write the Figure-3 style PNG
output_dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
hydra:                   # Hydra writes nothing of its own (no .hydra/, no log file): only output_dir
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
csv_name: wideband.csv
