"""Sensor responses: QE per colour, colour fractions (Eq. 2), and the built-in library.

`specutils_colorcal.sensor.response` holds `SensorResponse`;
`specutils_colorcal.sensor.library` the tables of the built-in sensors.
"""

from .response import SensorResponse, available_sensors, resolve_sensor

__all__ = ["SensorResponse", "available_sensors", "resolve_sensor"]
