"""The depth camera: pinhole rays, human cylinders, the embree ray caster and the GL rasteriser."""
