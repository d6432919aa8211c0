# Paper protocol plus the spec's 20-seed repeat for the statistics.
defaults:
  - articulation
  - _self_

comparison:
  runs: 20
scenarios:
  runs: 20
