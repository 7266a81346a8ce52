"""``codrone bench``: the simulator, NavNet, whole flights and the edge, measured."""
