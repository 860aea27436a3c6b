# Scale "paper", Shikra-RD sweeps: composed after configs/scale/paper.yaml. The data stay those of
# configs/data/shikra_rd.yaml ($SHIKRA_RD, $FLICKR30K); the HR frame is 448² as in the paper.
data:
  init_args:
    hr_size: 448
