"""Datasets and pretrained representations on disk."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query

from app.api.deps import SessionDep, SettingsDep
from app.api.schemas import (NO_NUL, DatasetDetail, DatasetList, DatasetOut, ErrorOut,
                             RepresentationList, RepresentationOut)
from app.services import datasets

router = APIRouter(prefix="/api", tags=["data"])


@router.get("/datasets", response_model=DatasetList)
def list_datasets(settings: SettingsDep) -> DatasetList:
    return DatasetList(items=[DatasetOut(**d) for d in datasets.list_datasets(settings)])


@router.get("/datasets/detail", response_model=DatasetDetail,
            responses={404: {"model": ErrorOut, "description": "no such dataset"}})
def dataset_detail(settings: SettingsDep,
                   path: Annotated[str, Query(max_length=4096, pattern=NO_NUL)]) -> DatasetDetail:
    try:
        return DatasetDetail(**datasets.dataset_detail(settings, path))
    except FileNotFoundError:
        raise HTTPException(404, f"no dataset {path!r} under the datasets directory") from None


@router.get("/representations", response_model=RepresentationList)
def list_representations(session: SessionDep, settings: SettingsDep) -> RepresentationList:
    return RepresentationList(items=[RepresentationOut(**r) for r in
                                     datasets.list_representations(session, settings)])
