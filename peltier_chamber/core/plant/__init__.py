"""Chamber plant models: identified switched FOPDT (Table 5), nonlinear physics (eqs 12-16)."""
