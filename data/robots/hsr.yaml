# traypack robot profile: the Toyota HSR (Human Support Robot) placing objects on a tray.
# `traypack pack --robot hsr` (or --robot data/robots/hsr.yaml) plans with this hand and this placement error.
schema: traypack.robot/1
name: hsr
hand:
  # The HSR's parallel gripper as the planner models it at release (docs/README "Hand clearance"):
  # two fingers 40 mm wide and 20 mm thick, 137 mm maximum opening.
  finger_width_mm: 40
  finger_thickness_mm: 20
  max_opening_mm: 137
placement_error:
  # 1-sigma error of where the robot puts an object relative to the plan, per axis of the tray frame, and of
  # its yaw. The project's own experiment II (`traypack demo`: the placements measured back from the photo of the
  # tray, `report --actual`) recovers the simulated robot's shifts to about this; it is the error of a robot
  # that localises the tray's marker before each placement (`traypack localize`) and grasps objects at their
  # centroids. The paper's experiment II measured the real HSR 1.65-2.83 cm (average Euclidean shift) off the
  # plan, i.e. sigma 13-23 mm per axis (mean shift = 1.25 sigma), dominated by grasps off the object's centre and
  # objects turning in the hand; plan with `--placement-sigma-mm 13` for a robot without those fixes.
  sigma_mm: 2.4
  yaw_sigma_deg: 0.5
sources:
  - "Paper, experiment II: average Euclidean shift of the centroids, 1.65 cm (set 3) to 2.83 cm (set 2)"
  - "traypack demo (experiment II on the rendered tray): placement error sigma 2.4 mm, yaw 0.5 deg"
