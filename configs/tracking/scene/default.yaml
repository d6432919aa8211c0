# perceptjax.systems.multirobot.TrackingScene: team, sensors and occluders (the world and the
# filter; the planners' sensor model may differ by planner.near_plane_margin).
# half_angle_x / half_angle_y (rad) keep the library's 28.5° × 21.5° (57° × 43° field of view).
num_robots: 3           # Table 3.1's team size
dt: 0.1                 # s
global_camera: [0.0, 0.0, 4.0]  # m
s_min: 0.5              # near plane of the view pyramid (m) [C]
s_max: 3.0              # far plane (m) [C]
occluder_radius: 0.25   # occluder disc at each quadrotor (m) [C]
sigma0: 0.02            # relative-sensor std at d_ref (m), quadratic in distance [C]
d_ref: 1.0              # m
velocity_std: 0.1       # quadrotor velocity noise (m/s)
target_accel_std: 1.0   # target white acceleration (m/s²)
clamp_noise_at_near_plane: false  # ablation: quartic noise clamped at the near plane
columns: []             # static columns [x, y, radius, height] (m); tracking_columns has two
column_spacing: 0.1     # a column is a stack of discs this far apart (m)
