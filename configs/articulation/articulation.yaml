# Active articulation model estimation (dissertation ch. 4): default scale (minutes on CPU).
# Paper scale + 20-seed statistics: python experiments/articulation.py --config-name articulation_paper
# Each group maps onto one config object of perceptjax.planning.articulation_study:
# sensor (SensorConfig), belief (BeliefConfig), tracker (TrackerConfig), demo (DemoConfig), comparison
# (ComparisonConfig), scenarios (ScenarioConfig), passive (PassiveConfig), calibration
# (CalibrationConfig); override a key as e.g. `sensor.gamma=2`.
defaults:
  - sensor: default
  - belief: default
  - tracker: default
  - demo: default
  - comparison: default
  - scenarios: default
  - passive: default
  - calibration: default
  - _self_

seed: 0
compilation_cache: true
progress: true
