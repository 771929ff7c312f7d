"""Learned query policies: a permutation-equivariant scorer trained with MaskablePPO."""
