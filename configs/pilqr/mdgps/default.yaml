# perceptjax.control.MDGPSConfig: the global network policy and its S-step (spec §3.10).
hidden: [32, 32]            # MDGPS network (spec: reacher 2x32, door 2x100)
sgd_steps: 2000             # S-step Adam steps per iteration
# Whiten the network's inputs (mean / std of the first S-step's data, public GPS practice).
# [choice] Off: on the reacher (MDGPS-PILQR, one seed) the network ended at 0.117 m with it
# and 0.158 m re-fitting it every S-step, against 0.085 m without (README ch. 6).
normalize_observations: false
# On-policy MDGPS: from the second iteration on, the samples come from the network
# (mu_theta(o) + L eps), not from the local policies (the dissertation's door).
on_policy: false
