# Shikra-RD (GPT4Gen referential dialogue, Flickr30K images): SHIKRA_RD points at the jsonl,
# FLICKR30K at the image folder. HR input 448 as in the paper's Shikra-RD experiment.
data:
  class_path: hilmd.data.ShikraRDDataModule
  init_args:
    data_file: $SHIKRA_RD
    image_root: $FLICKR30K
    answer_field: cot_with_ans
    split: [0.8, 0.1, 0.1]
    video_size: 224
    num_frames: 5
    hr_size: 448
    batch_size: 8
    num_workers: 8
    on_bad_sample: error
