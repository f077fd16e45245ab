name: force
version: 1
episodes: 100
summary: >-
  Force control: the agent commands the axial force, so puncture and the friction that grows
  with depth change the speed it gets; stopping on target needs the braking force ahead of time.
base: [default]
overrides:
  env: {control_mode: force}
