"""Field-by-field equality of frozen dataclasses holding numpy arrays (``==`` on them raises)."""

import numpy as np


def assert_same_fields(a, b, path: str = "value") -> None:
    """``a`` and ``b`` equal field by field, arrays bit for bit; the first difference is named by its path."""
    if hasattr(a, "__dataclass_fields__"):
        assert type(a) is type(b), path
        for name in a.__dataclass_fields__:
            assert_same_fields(getattr(a, name), getattr(b, name), f"{path}.{name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.shape == b.shape and np.array_equal(a, b), path
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_fields(x, y, f"{path}[{i}]")
    else:
        assert a == b, path
