"""Scene meshes in the project frame: loading files, procedural layouts, top-down maps."""
