# The shipped scenarios in the benchmark's order (a test keeps this list and the folder equal).
order: [default, force, moving_target, misaligned, latency, dropout, stiff, steep, insert_retract, hard,
        pushed_target]
