# perceptjax.planning.selfcal.SpaceConfig
duration: 30.0          # s, self-calibration trajectory length  [C] spec 6.10
pieces: 15              # polynomial pieces (2 s each)             [C]
degree: 6
continuity: 4
