"""Identification from measured frequency responses: the fit, its metrics, noise estimates, comparison."""
