# Joint lock on the Panda (docs/joint_lock.md): the tool's circle of
# examples/configs/panda_circle_lock.yaml, joint 2 or 4 locking at 1.5 s or 3.0 s (a
# quarter and five eighths of the way round), the circle placed with the tool starting at
# phase 0 or 180 deg (so that the arm moves the other way at the lock). The nominal NMPC,
# which does not know about the lock, against the lock-aware adaptive one.
# 2 x 2 x 2 scenarios x 2 variants = 16 runs of 5 s, about 1.5 min each on a 2-core machine.
#   toolbox sweep examples/sweeps/panda_lock.yaml --out runs/sweeps/panda_lock --workers 2
base: ../configs/panda_circle_lock.yaml
grid:
  faults.0.joint: [1, 3]
  faults.0.start_time: [1.5, 3.0]
  reference.phase_deg: [0.0, 180.0]
variants:
  nominal: {controller.wrappers: []}
  lock_aware: {}
save: metrics
