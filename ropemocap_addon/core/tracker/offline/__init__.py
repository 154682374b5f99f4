"""The default offline method: whole fragments labelled the surest first (:mod:`.fragment_labelling`),
then, after the character stage, every invented sample re-estimated from both ends of its gap
(:mod:`.gap_repair`, which weighs the candidates of :mod:`.fillers`, :mod:`.rope_dynamics` (the rope
simulated through long gaps) and :mod:`.hand_fill` (a held rope end carried with the hand)). The gap
repair also re-estimates the gaps an animator's corrections open (core.corrections)."""
