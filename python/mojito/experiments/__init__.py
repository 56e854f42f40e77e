"""Whole experiments: the demo (the README's main job) and the paper's ablation and scaling studies."""
