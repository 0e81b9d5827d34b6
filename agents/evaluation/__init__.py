"""Judging drivers: scores (J, J/J*, NS, IQM) and the held-out circuit evaluation (G_c, NS_c)."""
