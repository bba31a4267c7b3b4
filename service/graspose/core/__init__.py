"""The pure numeric core: geometry, kinematics, simulation, search and verification.

Nothing in this package imports web, gRPC or Redis code.
"""
