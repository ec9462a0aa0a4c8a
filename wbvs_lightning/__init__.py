"""Self-supervised wide-baseline visual servoing via 3D equivariance.

``wbvs_lightning.load(checkpoint)`` gives a trained model as a ``PoseEstimator``
(``estimator.py``)."""


def __getattr__(name: str):
    if name in ("load", "PoseEstimator"):
        from . import estimator

        return getattr(estimator, name)
    raise AttributeError(f"module 'wbvs_lightning' has no attribute {name!r}")
