"""sigmascope: the command line and the paper recipes; it only wires the layers together."""
