"""`uav gcs`: the fleet's MAVLink, carried by the fabric, on one ground-station port."""
