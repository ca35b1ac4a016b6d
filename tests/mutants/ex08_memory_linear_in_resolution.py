"""Mutant of ex08 (Problem 5): the grid's cell count is A / Delta instead of A / Delta^2."""

TARGET = "memory_formulas"
HINT = "has A / Delta^2 cells"


def memory_bytes(area, resolution, density, cell_bytes=4, landmark_bytes=56):
    if min(area, resolution, density, cell_bytes, landmark_bytes) <= 0:
        raise ValueError("every argument must be > 0")
    return cell_bytes * area / resolution, landmark_bytes * density * area


def break_even_resolution(density, cell_bytes=4, landmark_bytes=56):
    if min(density, cell_bytes, landmark_bytes) <= 0:
        raise ValueError("every argument must be > 0")
    return float(cell_bytes / (landmark_bytes * density))
