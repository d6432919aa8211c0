# Scenarios (Figs. 4.8-4.10, E2-E5; articulation_study.ScenarioConfig).
names: [door, eraser, locked_drawer, stapler]
actions: [4, 3, 7, 3]    # one count per scenario
runs: 5
mode: physics            # MuJoCo compliant pull, success = >= 7.5 cm along the action
strategy: kl
