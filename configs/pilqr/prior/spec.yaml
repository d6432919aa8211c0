# perceptjax.control.PriorConfig at the spec's settings (§3.2).
buffer: 20
max_clusters: 20
em_iters: 100
pool: false
warm_start: true            # EM starts from the previous iteration's GMM (public GPS code)
