"""Every table, imported in one place for Alembic and the tests."""

# imported for their effect (each model module registers its tables on Base.metadata), Base re-exported
from app.auth.models import Token  # noqa: F401
from app.batches.models import Batch, BatchBody, BatchSegment, TripState  # noqa: F401
from app.db import Base  # noqa: F401
from app.events.models import EventDetection, EventPassSpan, RoadEvent  # noqa: F401
from app.segments.models import AtomLink, Segment, SegmentAtom, SegmentLink, SegmentPass, SegmentVehicle  # noqa: F401
from app.vehicles.models import ObserverDesignRow, Vehicle, VehicleModelRow  # noqa: F401
