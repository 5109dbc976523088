"""The crop-row mission (thesis Fig. 38) as a sans-IO state machine, its types and its geometry."""
