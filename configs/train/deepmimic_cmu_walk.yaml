# DeepMimic imitation of a retargeted human walk: two steps of CMU 131_01 (4.0–6.0 s) on the G1, 50 fps.
# The squat recipe (deepmimic_squat.yaml, the shipped policy's) on a motion file instead of a bundled clip.
#
# Make the clip first (about 5 s on a 2-core CPU; see docs/retarget.md), then train:
#
#   g1stack motion retarget ../shared/data/mocap/cmu/131_01_walk.bvh --map configs/retarget/cmu.yaml \
#       --start 4.0 --end 6.0 -o out/retarget/cmu_walk.npz
#   g1stack train --config configs/train/deepmimic_cmu_walk.yaml
#
# Another file: --motion PATH.npz (or --set 'env.motions=[PATH.npz]').
extends: deepmimic_squat.yaml
env:
  motions: [out/retarget/cmu_walk.npz]   # a g1stack motion file (path relative to the working directory)
