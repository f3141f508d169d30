"""The interop layer: the finger written for other tools (Abaqus/CalculiX decks, SOFA scenes) and
CalculiX run on them. Results of other tools come back through `trhbench.outputs.importer`."""
