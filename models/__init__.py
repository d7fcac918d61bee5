"""The robot models shipped with deltaftc (MJCF, meshes, parameters); see delta3p2us/README.md."""
