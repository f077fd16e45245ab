name: insert_retract
version: 1
episodes: 100
summary: >-
  The paper's insertion then retraction: reach the target, dwell, and bring the tip back out
  to the entry surface, tracked all the way (the retraction drags the tissue back along).
base: [default]
overrides:
  env: {task: insert_retract}
