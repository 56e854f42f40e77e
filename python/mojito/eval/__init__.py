"""Evaluation: plan scenes with an agent, score them with the PDM scorer, follow instructions, measure diversity."""
