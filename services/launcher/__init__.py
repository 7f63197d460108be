"""Starts and supervises a deployment profile: a Zenoh router and the profile's services as processes."""
