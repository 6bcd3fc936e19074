"""Chatter stability: b_max, turning and milling lobes, the delay equation, root loci over K_D, PD optima."""
