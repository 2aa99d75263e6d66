frame_id: base_footprint
verdict: good
reprojection_error_px: 0.0417
poses:
- name: 007_tuna_fish_can
  kind: object
  step: 0
  header:
    frame_id: base_footprint
  pose:
    position:
      x: -0.054964
      y: -0.043182
      z: 0.40731
    orientation:
      x: -0.20337868
      y: -0.07399878
      z: -0.16952054
      w: 0.96146975
- name: 007_tuna_fish_can
  kind: hand
  step: 0
  header:
    frame_id: base_footprint
  pose:
    position:
      x: -0.058851
      y: -0.021125
      z: 0.455345
    orientation:
      x: 0.96146975
      y: -0.16952054
      z: 0.07399878
      w: 0.20337868
- name: 008_pudding_box
  kind: object
  step: 1
  header:
    frame_id: base_footprint
  pose:
    position:
      x: 0.170394
      y: -0.109894
      z: 0.456179
    orientation:
      x: -0.19613549
      y: 0.09148541
      z: 0.55999266
      w: 0.7997309
- name: 008_pudding_box
  kind: hand
  step: 1
  header:
    frame_id: base_footprint
  pose:
    position:
      x: 0.166361
      y: -0.087004
      z: 0.506027
    orientation:
      x: 0.7997309
      y: 0.55999266
      z: -0.09148541
      w: 0.19613549
- name: 025_mug
  kind: object
  step: 2
  header:
    frame_id: base_footprint
  pose:
    position:
      x: 0.038175
      y: 0.092628
      z: 0.352484
    orientation:
      x: -0.17729643
      y: -0.12411561
      z: -0.41259095
      w: 0.88483332
- name: 025_mug
  kind: hand
  step: 2
  header:
    frame_id: base_footprint
  pose:
    position:
      x: 0.03084
      y: 0.134246
      z: 0.443116
    orientation:
      x: 0.88483332
      y: -0.41259095
      z: 0.12411561
      w: 0.17729643
- name: 006_mustard_bottle
  kind: object
  step: 3
  header:
    frame_id: base_footprint
  pose:
    position:
      x: 0.213393
      y: 0.032112
      z: 0.394451
    orientation:
      x: -0.14619561
      y: 0.1595793
      z: 0.82340952
      w: 0.5245551
- name: 006_mustard_bottle
  kind: hand
  step: 3
  header:
    frame_id: base_footprint
  pose:
    position:
      x: 0.197992
      y: 0.119509
      z: 0.584779
    orientation:
      x: 0.5245551
      y: 0.82340952
      z: -0.1595793
      w: 0.14619561
