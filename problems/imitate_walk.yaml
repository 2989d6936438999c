# Imitation as a problem file, in the same family as the steering problems: what
# `diffwalk imitate ../mocap/walk.bvh` does, with its configuration's keys beside task: imitate.
#   diffwalk train problems/imitate_walk.yaml --out runs/imitate_walk
# Keys: diffwalk/learn/config.py (ImitateConfig); clip is relative to this file.
task: imitate
clip: ../mocap/walk.bvh
character: walker
strength: human
method: gradient
