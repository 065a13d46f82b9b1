"""The two demos, each a command and a make target.

`pipeline` is `make demo` (`oscar quick`): the paper's procedure end to end at a small size
(pretraining, OSC and OSCAR trained and evaluated), then the released models beside the paper's
numbers and side by side on video (`showcase`).

`simulator` is `make sim-demo` (`oscar demo`): the simulator and controllers without learning,
a Panda holding its pose while kicked (`simulator.hold_pose`) and the scripted OSC expert
tracing paths (`simulator.trace`).
"""
