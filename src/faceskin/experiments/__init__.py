"""Chains over the whole system: the demo, recovery against ground truth, population builds."""
