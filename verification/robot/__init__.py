"""The robot description: the jets and home posture (RobotSpec), the generated URDF (cached),
its model perturbations, and the trimmed start postures. Floor 1 of verification/."""
