"""Asset builders: furniture, target objects, uncommon objects, their meshes and textures."""
