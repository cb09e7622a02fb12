//! Windows and batches as dicts of NumPy arrays (each owning the Rust vector it was made
//! from), and back: a dict of arrays as a [`Batch`] for the model, its shapes checked.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use soccerdata::joints::JOINT_COUNT;
use soccerdata::model::game_state_index;
use soccerdata::recording::GameState;
use soccerdata::window::{Batch, Window, WindowSpec};

/// Every game state; a window's `game_state` is its code, the model's embedding row.
const GAME_STATES: [GameState; 4] = [
    GameState::Playing,
    GameState::Positioning,
    GameState::Stopped,
    GameState::Unknown,
];

/// The names of the game states in the order of their codes.
pub fn game_state_names() -> Vec<&'static str> {
    let mut states = GAME_STATES;
    states.sort_by_key(|&g| game_state_index(g));
    states.iter().map(|g| g.as_str()).collect()
}

fn game_state_of(code: i64) -> Option<GameState> {
    GAME_STATES
        .into_iter()
        .find(|&g| game_state_index(g) == code)
}

/// `v` as an array of `shape` that owns `v`.
fn array<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, v).reshape(shape)?.into_any())
}

/// `rest` behind a leading batch axis of `n`, or alone for one window (`single`).
fn with_batch_axis(single: bool, n: usize, rest: &[usize]) -> Vec<usize> {
    let mut s = if single { vec![] } else { vec![n] };
    s.extend_from_slice(rest);
    s
}

/// A batch as a dict of arrays with a leading batch axis of `b.size`; `single` drops that
/// axis (one window, as `Windows[k]` hands it out).
pub fn batch_dict<'py>(
    py: Python<'py>,
    b: Batch,
    spec: &WindowSpec,
    feature_dims: usize,
    single: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let n = b.size;
    let (h, f, k) = (spec.history, spec.target, spec.image_history);
    let lead = |rest: &[usize]| with_batch_axis(single, n, rest);
    let d = PyDict::new(py);
    let ints = |v: Vec<i64>| -> PyResult<Bound<'py, PyAny>> {
        if single {
            Ok(v[0].into_pyobject(py)?.into_any())
        } else {
            array(py, v, &[n])
        }
    };
    d.set_item(
        "recording",
        ints(b.positions.iter().map(|p| p.0 as i64).collect())?,
    )?;
    d.set_item(
        "tick",
        ints(b.positions.iter().map(|p| p.1 as i64).collect())?,
    )?;
    d.set_item("tick_time_ns", ints(b.tick_time_ns)?)?;
    d.set_item(
        "game_state",
        ints(b.game_state.iter().map(|&g| game_state_index(g)).collect())?,
    )?;
    d.set_item(
        "joint_state",
        array(py, b.joint_state, &lead(&[h, JOINT_COUNT]))?,
    )?;
    d.set_item(
        "joint_command_history",
        array(py, b.joint_command_history, &lead(&[h, JOINT_COUNT]))?,
    )?;
    d.set_item(
        "rotation",
        array(py, b.orientation, &lead(&[h, spec.orientation.dims()]))?,
    )?;
    d.set_item("pad", array(py, b.pad, &lead(&[h]))?)?;
    d.set_item("target", array(py, b.target, &lead(&[f, JOINT_COUNT]))?)?;
    let image_pad: Vec<bool> = b.image_times_ns.iter().map(Option::is_none).collect();
    let image_times: Vec<i64> = b.image_times_ns.iter().map(|t| t.unwrap_or(0)).collect();
    d.set_item("image_times_ns", array(py, image_times, &lead(&[k]))?)?;
    d.set_item("image_pad", array(py, image_pad, &lead(&[k]))?)?;
    if spec.images {
        let side = spec.image_size as usize;
        d.set_item("images", array(py, b.images, &lead(&[k, side, side, 3]))?)?;
    }
    if spec.features {
        d.set_item(
            "features",
            array(py, b.features, &lead(&[k, feature_dims]))?,
        )?;
    }
    Ok(d)
}

/// What a model takes: a window's or a batch's shapes under its spec.
pub struct Expected<'a> {
    pub spec: &'a WindowSpec,
    /// Floats per frame when the model takes stored features.
    pub feature_dims: usize,
}

/// The windows of the dict `d` (one window, or a batch with a leading axis), every array
/// checked against `want` (a wrong shape is a `ValueError` naming the field), and whether it
/// held one window.
pub fn dict_windows(d: &Bound<'_, PyDict>, want: &Expected<'_>) -> PyResult<(Vec<Window>, bool)> {
    let spec = want.spec;
    let js: PyReadonlyArrayDyn<'_, f32> = field(d, "joint_state")?.extract()?;
    let single = js.ndim() == 2;
    let n = if single { 1 } else { js.shape()[0] };
    let (h, f, k) = (spec.history, spec.target, spec.image_history);
    let shape = |rest: &[usize]| with_batch_axis(single, n, rest);
    let joint_state = typed::<f32>(d, "joint_state", &shape(&[h, JOINT_COUNT]))?;
    let commands = typed::<f32>(d, "joint_command_history", &shape(&[h, JOINT_COUNT]))?;
    let orientation = typed::<f32>(d, "rotation", &shape(&[h, spec.orientation.dims()]))?;
    let pad = typed::<bool>(d, "pad", &shape(&[h]))?;
    let target = match d.get_item("target")? {
        Some(_) => typed::<f32>(d, "target", &shape(&[f, JOINT_COUNT]))?,
        None => vec![0.0; n * f * JOINT_COUNT],
    };
    let ints = |name: &str| -> PyResult<Vec<i64>> {
        match single {
            true => Ok(vec![field(d, name)?.extract::<i64>()?]),
            false => typed::<i64>(d, name, &[n]),
        }
    };
    let mut game_state = Vec::with_capacity(n);
    for c in ints("game_state")? {
        game_state.push(game_state_of(c).ok_or_else(|| {
            PyValueError::new_err(format!(
                "game_state {c}: the codes are 0 to {} ({})",
                GAME_STATES.len() - 1,
                game_state_names().join(", ")
            ))
        })?);
    }
    let times = typed::<i64>(d, "image_times_ns", &shape(&[k]))?;
    let image_pad = typed::<bool>(d, "image_pad", &shape(&[k]))?;
    let image_times_ns: Vec<Option<i64>> = times
        .iter()
        .zip(&image_pad)
        .map(|(&t, &p)| (!p).then_some(t))
        .collect();
    let side = spec.image_size as usize;
    let images = match spec.images {
        true => typed::<u8>(d, "images", &shape(&[k, side, side, 3]))?,
        false => Vec::new(),
    };
    let features = match spec.features {
        true => typed::<f32>(d, "features", &shape(&[k, want.feature_dims]))?,
        false => Vec::new(),
    };
    let tick_time_ns = match d.get_item("tick_time_ns")? {
        Some(_) => ints("tick_time_ns")?,
        None => vec![0; n],
    };
    let windows = (0..n)
        .map(|i| Window {
            recording: 0,
            tick: 0,
            tick_time_ns: tick_time_ns[i],
            joint_state: part(&joint_state, i, n),
            joint_command_history: part(&commands, i, n),
            orientation: part(&orientation, i, n),
            pad: part(&pad, i, n),
            game_state: game_state[i],
            image_times_ns: part(&image_times_ns, i, n),
            images: part(&images, i, n),
            features: part(&features, i, n),
            target: part(&target, i, n),
        })
        .collect();
    Ok((windows, single))
}

/// Window `i`'s share of a field holding `n` windows' values, one after the other.
fn part<T: Clone>(v: &[T], i: usize, n: usize) -> Vec<T> {
    let each = v.len() / n;
    v[i * each..(i + 1) * each].to_vec()
}

fn field<'py>(d: &Bound<'py, PyDict>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(name)?
        .ok_or_else(|| PyValueError::new_err(format!("the window has no `{name}`")))
}

/// Field `name` as a flat vector of `T`, which must have `shape`.
fn typed<T: numpy::Element + Copy>(
    d: &Bound<'_, PyDict>,
    name: &str,
    shape: &[usize],
) -> PyResult<Vec<T>> {
    let a: PyReadonlyArrayDyn<'_, T> = field(d, name)?.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "`{name}` must be a NumPy array of {}",
            std::any::type_name::<T>()
        ))
    })?;
    if a.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "`{name}` has shape {:?}, the model takes {shape:?}",
            a.shape()
        )));
    }
    Ok(a.as_array().iter().copied().collect())
}
