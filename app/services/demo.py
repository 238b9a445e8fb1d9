"""The one-click demo: behaviour cloning on one Hopper demonstration, then an evaluate job
that renders a rollout of the trained policy once training has succeeded."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.services.submissions import check_queue_room, launch_job
from app.settings import Settings
from app.storage.models import Job

DEMO_STEPS = 3000


def submit_demo(session: Session, *, settings: Settings, user: str) -> Job:
    """Queue the demo's two jobs for ``user``; returns the training job (the caller
    commits)."""
    check_queue_room(session, settings, user, adding=2)  # both or neither
    train = launch_job(
        session, settings=settings, user=user, kind="imitate", tags=["demo"],
        name="demo: bc hopper",
        config={"algo": "bc", "task": "hopper", "expert_episodes": 1, "steps": DEMO_STEPS,
                "seed": 0, "eval_every": 1000, "eval_episodes": 5, "log_every": 50,
                "checkpoint_every": 1000})
    launch_job(session, settings=settings, user=user, kind="evaluate", tags=["demo"],
               name="demo: rollout video", after_id=train.id, parent_id=train.id,
               config={"task": "hopper", "policy": train.run_dir, "episodes": 5})
    return train
