"""Collision avoidance: DroNet (ResNet-8) on C1, publishing CollisionRisk."""
