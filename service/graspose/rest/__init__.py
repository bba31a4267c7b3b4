"""The REST adapter (FastAPI): ``create_app(settings)`` builds the app."""

from graspose.rest.app import create_app

__all__ = ["create_app"]
