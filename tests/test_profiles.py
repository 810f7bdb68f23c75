"""Tests of console.profiles: the SQLite store of patient profiles and sessions."""

from __future__ import annotations

import math

import pytest

from console.profiles import DB_FILENAME, ProfileStore, ProfileStoreError
from console.ui.presets import PRESETS, preset
from sim.patient import PatientProfile


@pytest.fixture
def store(tmp_path):
    s = ProfileStore(tmp_path / "data")
    yield s
    s.close()


def test_database_file_is_created_in_the_data_dir(tmp_path):
    store = ProfileStore(tmp_path / "new" / "dir")
    assert (tmp_path / "new" / "dir" / DB_FILENAME).is_file()
    store.close()


def test_save_then_find_returns_the_same_profile(store):
    profile = PatientProfile("p-001", "female", 1.64, 58.5, impairment=0.3, side="left")
    saved = store.save_patient(profile)
    found = store.find_patient("p-001")
    assert found is not None
    assert found.id == saved.id
    assert found.profile == profile


def test_saving_the_same_pseudonym_updates_instead_of_duplicating(store):
    first = store.save_patient(PatientProfile("p-002", height_m=1.70))
    second = store.save_patient(PatientProfile("p-002", height_m=1.72))
    assert first.id == second.id
    assert [p.profile.height_m for p in store.patients()] == [1.72]


def test_profiles_persist_across_reopen(tmp_path):
    s = ProfileStore(tmp_path)
    s.save_patient(PatientProfile("keep-me", mass_kg=81.0))
    s.close()
    again = ProfileStore(tmp_path)
    kept = again.find_patient("keep-me")
    assert kept is not None
    assert kept.profile.mass_kg == 81.0
    again.close()


def test_invalid_profile_mapping_is_refused_by_field_name(store):
    with pytest.raises(ProfileStoreError, match="height_m"):
        store.save_patient({"pseudonym": "x", "height_m": 3.5})
    assert store.patients() == []


def test_session_round_trip_with_metrics_and_recording_path(store):
    patient = store.save_patient(PatientProfile("p-003"))
    sid = store.open_session(
        patient_id=patient.id,
        device="myoshirt",
        mode="IF",
        station="bench",
        exercise={"kind": "sine", "frequency_hz": 0.25},
        mcap_path="/data/recordings/a.mcap",
        started_s=1000.0,
    )
    open_record = store.session(sid)
    assert open_record.stopped_s is None and open_record.duration_s is None
    closed = store.close_session(
        sid,
        duration_s=12.5,
        metrics={"force_rmse_n": 3.4, "bad": math.nan},
        end_reason="stop",
        stopped_s=1013.0,
    )
    assert closed.duration_s == 12.5
    assert closed.metrics == {"force_rmse_n": 3.4}  # NaN dropped: JSON has none
    assert closed.mcap_path == "/data/recordings/a.mcap"
    assert closed.exercise == {"kind": "sine", "frequency_hz": 0.25}
    assert closed.end_reason == "stop"


def test_metric_history_lists_closed_sessions_oldest_first(store):
    patient = store.save_patient(PatientProfile("p-004"))
    values = [5.0, 4.0, 3.5]
    for i, v in enumerate(values):
        sid = store.open_session(
            patient_id=patient.id,
            device="myoshirt",
            mode="IF",
            station="s",
            exercise={},
            mcap_path=None,
            started_s=100.0 + i,
        )
        store.close_session(sid, duration_s=10.0, metrics={"force_rmse_n": v}, end_reason="stop")
    store.open_session(
        patient_id=patient.id,
        device="myoshirt",
        mode="IF",
        station="s",
        exercise={},
        mcap_path=None,
    )
    history = store.metric_history(patient.id, "force_rmse_n")
    assert [v for _, v in history] == values
    assert len(store.sessions(patient.id)) == 4


def test_sessions_of_other_patients_are_not_listed(store):
    a = store.save_patient(PatientProfile("a"))
    b = store.save_patient(PatientProfile("b"))
    store.open_session(
        patient_id=a.id, device="myoshirt", mode="DF", station="s", exercise={}, mcap_path=None
    )
    assert store.sessions(b.id) == []
    assert len(store.sessions()) == 1


def test_unknown_ids_are_refused(store):
    with pytest.raises(ProfileStoreError, match="patient_id"):
        store.open_session(
            patient_id=99, device="myoshirt", mode="IF", station="s", exercise={}, mcap_path=None
        )
    with pytest.raises(ProfileStoreError, match="session_id"):
        store.close_session(42, duration_s=1.0, metrics={}, end_reason="stop")
    with pytest.raises(ProfileStoreError, match="duration_s"):
        sid = store.open_session(
            patient_id=None, device="myoshirt", mode="IF", station="s", exercise={}, mcap_path=None
        )
        store.close_session(sid, duration_s=-1.0, metrics={}, end_reason="stop")


def test_presets_are_valid_profiles_with_the_published_numbers():
    assert len({p.profile.pseudonym for p in PRESETS}) == len(PRESETS)
    us = preset("95th-percentile US male (1.87 m, 128.8 kg)").profile
    assert (us.sex, us.height_m, us.mass_kg) == ("male", 1.87, 128.8)
    d = preset("RAUPEX operator D (man, 1.72 m, 74 kg)").profile
    assert (d.height_m, d.mass_kg, d.upper_arm_m, d.forearm_m) == (1.72, 74.0, 0.308, 0.255)
    masses = sorted(
        p.profile.mass_kg for p in PRESETS if p.profile.pseudonym.startswith("myoshirt")
    )
    assert masses == [53.0, 80.0]
    with pytest.raises(KeyError, match="preset must be one of"):
        preset("nobody")


def test_presets_store_and_reload(store):
    for p in PRESETS:
        store.save_patient(p.profile)
    assert {s.profile for s in store.patients()} == {p.profile for p in PRESETS}
