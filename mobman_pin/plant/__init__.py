"""The plant: what the controller does not see.

* :mod:`~mobman_pin.plant.motors`: DC motors, L_a I' = v - R_a I - K_e G_r B^T q' (eq. (3.1));
* :mod:`~mobman_pin.plant.plant`: :class:`Plant`, the true robot stepped with its motors;
* :mod:`~mobman_pin.plant.contact`: unilateral contact, friction, contact loss;
* :mod:`~mobman_pin.plant.sensors`: what the controller measures (encoders, noise, delays).
"""
