# tab:joint: detection and captioning trained jointly (Eq. 6) or independently: two separately
# trained models, one per task (caption_only, detection_only); the table's "independent" row takes
# the captions of the one and the boxes of the other (sweeps/ablation-joint.paper.yaml).
name: ablation-joint
description: "HiLM-D tab:joint: independent (a caption model and a detection model) vs joint training"
method: grid
metric:
  name: test/miou
  goal: maximize
parameters:
  model.init_args.vision.st_adapter:
    value: false
  model.init_args.loss.mode:
    values: [caption_only, detection_only, joint]
command:
  - ${env}
  - python
  - -m
  - hilmd.cli
  - fit
  - --config
  - configs/hilmd.yaml
  - --config
  - configs/data/drama.yaml

  - --config
  - configs/scale/paper.yaml
  - --test_after_fit=true
  - ${args}
