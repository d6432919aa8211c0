# Strategy comparison on the cabinet door (Fig. 4.7, E1; articulation_study.ComparisonConfig).
strategies: [kl, entropy, random]   # kl | entropy | mi | random
runs: 5
actions: 7
mode: threshold          # the dissertation's 30-degree rule (Fig. 4.7)
still: true              # threshold mode: the door stays still (the authors' runs)
