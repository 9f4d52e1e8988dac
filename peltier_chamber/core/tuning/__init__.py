"""Identification of FOPDT models from step tests and the tuning rules of Tables 3 and 4."""
