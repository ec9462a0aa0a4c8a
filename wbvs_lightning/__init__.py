"""Self-supervised wide-baseline visual servoing via 3D equivariance.

``wbvs_lightning.load(checkpoint)`` gives a trained model as a ``PoseEstimator``
(``estimator.py``); ``wbvs_lightning.load_servo(checkpoint)`` the whole servo controller as a
``Servo`` for any camera (``servo/api.py``)."""


def __getattr__(name: str):
    if name in ("load", "PoseEstimator"):
        from . import estimator

        return getattr(estimator, name)
    if name in ("load_servo", "Servo", "ServoConfig", "ServoStep"):
        from .servo import api

        return getattr(api, name)
    raise AttributeError(f"module 'wbvs_lightning' has no attribute {name!r}")
