"""The plant and what surrounds it: the pendulum's dynamics, the actuator, the sensors, the disturbances."""
