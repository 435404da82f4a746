"""User-supplied meshes (OBJ/STL/PLY/GLB) as assets."""
