# The door demonstration, calibrated to Fig. 4.8's starting belief (articulation_study.DemoConfig).
door_poses: 20           # tracked poses of the opening (10 Hz)
door_opening_deg: 22.0   # opening angle [deg]
