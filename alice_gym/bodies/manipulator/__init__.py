"""The manipulator body: a SCARA arm with a suction cup in MuJoCo (report 9.4.2)."""
