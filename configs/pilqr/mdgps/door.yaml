# perceptjax.control.MDGPSConfig: the door's network (spec: 2 x 100).
defaults:
  - default
  - _self_
hidden: [100, 100]
