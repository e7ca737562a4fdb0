"""Monitoring timelines (``vbi monitor``): hours of traffic flow, ambient vibration, temperature and damage
events on one bridge, solved record by record into one continuous store (docs/monitoring.md)."""
