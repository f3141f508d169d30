"""The interop layer: the finger written for other tools and read back from them (Abaqus/CalculiX
decks, SOFA scenes, results imported from any simulator)."""
