//! Host data ↔ burn tensors, and module weights written atomically.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};

pub fn tensor1(v: Vec<f32>, dev: &Device) -> Tensor<1> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), dev)
}
pub fn tensor2(v: Vec<f32>, shape: [usize; 2], dev: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), dev)
}
pub fn tensor3(v: Vec<f32>, shape: [usize; 3], dev: &Device) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), dev)
}
/// All values of a tensor, row-major.
pub fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap_or_default()
}

/// A weights file that could not be written or read. burn's own errors carry no
/// `std::error::Error` source, so their text is kept.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("cannot encode weights for '{path}': {message}")]
    Encode { path: PathBuf, message: String },
    #[error("cannot write '{path}': {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("'{path}' does not exist")]
    Missing { path: PathBuf },
    #[error("'{path}' does not load into this architecture: {message}")]
    Load { path: PathBuf, message: String },
}

/// Save a module's parameters (burnpack) to `path` through a temporary file and a rename, so a
/// killed run never leaves a half-written file.
pub fn write_module_atomic<M: Module>(module: M, path: &Path) -> Result<(), WeightsError> {
    let bytes = module
        .into_record()
        .into_bytes()
        .map_err(|e| WeightsError::Encode {
            path: path.to_path_buf(),
            message: format!("{e:?}"),
        })?;
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &bytes[..]).map_err(|source| WeightsError::Write {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, path).map_err(|source| WeightsError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Load parameters saved by [`write_module_atomic`] into `module` (which fixes the shapes); a
/// missing, corrupt or mis-shaped file is an error, not a panic.
pub fn read_module<M: Module>(module: M, path: &Path) -> Result<M, WeightsError> {
    if !path.is_file() {
        return Err(WeightsError::Missing {
            path: path.to_path_buf(),
        });
    }
    module.try_load_file(path).map_err(|e| WeightsError::Load {
        path: path.to_path_buf(),
        message: format!("{e:?}"),
    })
}

/// True when every float parameter of the module is finite.
pub fn module_finite<M: Module>(module: &M) -> bool {
    struct Finite(bool);
    impl burn::module::ModuleVisitor for Finite {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if self.0 {
                self.0 = to_vec(param.val()).iter().all(|v| v.is_finite());
            }
        }
    }
    let mut v = Finite(true);
    module.visit(&mut v);
    v.0
}
