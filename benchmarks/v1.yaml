# Benchmark suite v1 (evaluation/suites.py; benchmarks/README.md). Frozen: a change to any
# field or to any pile it names changes the suite's hash, and results of two hashes are never
# ranked together. Tune on dev; report on test.
name: v1
description: >-
  Random piles of seed 4409 (test) and 4410 (dev), the seven Table II scenarios and the six
  task piles (a mug to pour or hand over); Table II and task piles at held-out trials in test.
test:
  generated:
    # 100 random piles of a seed no one tunes on, each at trial 0 (as make_piles + sweep --trials 1).
    - {name: random_4409, layout: random, seed: 4409, first: 0, count: 100, bags: [6, 12], trials: "0"}
  scenarios:
    # Paper 000's Table II scenarios at the held-out trials.
    - files:
        - ../models/scenarios/buried.yaml
        - ../models/scenarios/fan.yaml
        - ../models/scenarios/four_square.yaml
        - ../models/scenarios/hierarchical_line.yaml
        - ../models/scenarios/mixed_pile.yaml
        - ../models/scenarios/single_visible.yaml
        - ../models/scenarios/twin_touching.yaml
      trials: "100-109"
    # The task piles: an object target with a task (task-grasp success is scored on these).
    - files:
        - ../models/scenarios/mug_pour.yaml
        - ../models/scenarios/mug_handover.yaml
        - ../models/scenarios/mug_a_pour.yaml
        - ../models/scenarios/mug_a_handover.yaml
        - ../models/scenarios/mug_c_pour.yaml
        - ../models/scenarios/mug_c_handover.yaml
      trials: "100-102"
dev:
  generated:
    - {name: random_4410, layout: random, seed: 4410, first: 0, count: 20, bags: [6, 12], trials: "0"}
  scenarios:
    - files:
        - ../models/scenarios/buried.yaml
        - ../models/scenarios/fan.yaml
        - ../models/scenarios/four_square.yaml
        - ../models/scenarios/hierarchical_line.yaml
        - ../models/scenarios/mixed_pile.yaml
        - ../models/scenarios/single_visible.yaml
        - ../models/scenarios/twin_touching.yaml
      trials: "0-9"
    - files:
        - ../models/scenarios/mug_pour.yaml
        - ../models/scenarios/mug_handover.yaml
        - ../models/scenarios/mug_a_pour.yaml
        - ../models/scenarios/mug_a_handover.yaml
        - ../models/scenarios/mug_c_pour.yaml
        - ../models/scenarios/mug_c_handover.yaml
      trials: "0-2"
