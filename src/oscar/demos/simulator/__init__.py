"""`make sim-demo` (`oscar demo`): short, self-contained simulator demonstrations that write a
table and a video: the Panda holding its pose under gravity compensation while kicked
(`hold_pose`), the scripted OSC expert tracing a circle and the cursive stroke (`trace`)."""
