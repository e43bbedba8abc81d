"""Sensor responses: QE per colour, colour fractions (Eq. 2), and the built-in library.

`specutils_colorcal.sensor.response` holds `SensorResponse`;
`specutils_colorcal.sensor.library` the tables of the built-in sensors and
`specutils_colorcal.sensor.cameras` the 51 measured cameras shipped with the package.
The names below load on first use, so listing the library (``colorcal sensors list``)
does not import the interpolation machinery.
"""

from importlib import import_module

__all__ = ["SensorResponse", "available_sensors", "resolve_sensor"]


def __getattr__(name):
    if name in __all__:
        value = getattr(import_module(".response", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
