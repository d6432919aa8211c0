# perceptjax.learning.baselines.BaselineSweep: no baselines.
algorithms: []
