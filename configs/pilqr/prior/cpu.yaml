# perceptjax.control.PriorConfig at CPU scale.
buffer: 20                  # trajectories per condition in the GMM prior
max_clusters: 8             # spec: 20 (prior=spec); 8 keeps EM cheap on two CPU cores
em_iters: 30                # spec: 100 (prior=spec)
pool: false                 # pool the prior over conditions (reacher, N = 3)
warm_start: true            # EM starts from the previous iteration's GMM (public GPS code)
