"""The one-click demo: behaviour cloning on one Hopper demonstration, then an evaluate job
that renders a rollout of the trained policy once training has succeeded."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.services import jobs
from app.settings import Settings
from app.storage.models import Job

DEMO_STEPS = 3000


def submit_demo(session: Session, *, settings: Settings) -> Job:
    """Queue the demo's two jobs; returns the training job (the caller commits)."""
    train = jobs.create_job(
        session, settings=settings, kind="imitate", tags=["demo"], name="demo: bc hopper",
        config={"algo": "bc", "task": "hopper", "expert_episodes": 1, "steps": DEMO_STEPS,
                "seed": 0, "eval_every": 1000, "eval_episodes": 5, "log_every": 50,
                "checkpoint_every": 1000})
    jobs.create_job(session, settings=settings, kind="evaluate", tags=["demo"],
                    name="demo: rollout video", after_id=train.id, parent_id=train.id,
                    config={"task": "hopper", "policy": train.run_dir, "episodes": 5})
    return train
