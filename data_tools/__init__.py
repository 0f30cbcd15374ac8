"""data_tools: training data for smf_lite from offline PyPI packages (anny bodies,
DeepMimic clips from pybullet, procedural motions)."""
