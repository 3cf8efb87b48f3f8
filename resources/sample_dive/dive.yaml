name: synth-normal-s7
date: '2023-05-01'
overlay_mask: overlay.png
crop: null
camera: null
frame_step_s: 1.5
dump_years:
- 1947
- 1961
synthetic:
  seed: 7
  difficulty: normal
  generator: '1'
