# Paper protocol plus the spec's 20-seed repeat for the statistics.
defaults:
  - articulation
  - _self_
comparison_runs: 20
scenario_runs: 20
