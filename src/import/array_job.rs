//! Which part of a bag list this process imports when a batch scheduler runs the import as
//! an array job (`import --shard auto`): the task's place in the array, read from the
//! variables each scheduler sets, as the 1-based `K/N` that `--shard` takes.

/// Why no shard could be read from the environment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ArrayJobError {
    #[error("not in an array job: none of {0} is set")]
    NotInArrayJob(String),
    #[error("{var}={value}: not a whole number")]
    NotANumber { var: &'static str, value: String },
    #[error(
        "{scheduler} gives this task's index but not the array's size: say it, --shard auto/N"
    )]
    NoCount { scheduler: &'static str },
    #[error("{scheduler}: task {index} of {count} is outside the array (a list of ids rather than a range? give --shard K/N)")]
    OutOfRange {
        scheduler: &'static str,
        index: i64,
        count: i64,
    },
}

/// The task's 0-based place in the array, and the array's size when the scheduler gives it.
struct Place {
    scheduler: &'static str,
    index: i64,
    count: Option<i64>,
}

/// The shard (`K` of `N`, 1-based) of this task of an array job, from the variables `var`
/// reads (the process environment in `import`): Slurm (`SLURM_ARRAY_TASK_ID`, `_MIN`,
/// `_STEP`, `_COUNT`), Grid Engine (`SGE_TASK_ID`, `_FIRST`, `_LAST`, `_STEPSIZE`), LSF
/// (`LSB_JOBINDEX`, `_END`, `_STEP`, an array from 1), PBS Pro (`PBS_ARRAY_INDEX`),
/// Kubernetes indexed jobs (`JOB_COMPLETION_INDEX`) and AWS Batch
/// (`AWS_BATCH_JOB_ARRAY_INDEX`), tried in that order. `count` (`--shard auto/N`) gives N
/// where the scheduler does not, and wins where it does.
pub fn array_shard(
    count: Option<usize>,
    var: impl Fn(&str) -> Option<String>,
) -> Result<(usize, usize), ArrayJobError> {
    let place = place(&var)?;
    let n = match (count, place.count) {
        (Some(n), _) => n as i64,
        (None, Some(n)) => n,
        (None, None) => {
            return Err(ArrayJobError::NoCount {
                scheduler: place.scheduler,
            })
        }
    };
    if place.index < 0 || place.index >= n {
        return Err(ArrayJobError::OutOfRange {
            scheduler: place.scheduler,
            index: place.index,
            count: n,
        });
    }
    Ok((place.index as usize + 1, n as usize))
}

fn place(var: &impl Fn(&str) -> Option<String>) -> Result<Place, ArrayJobError> {
    let num = |name: &'static str| -> Result<Option<i64>, ArrayJobError> {
        match var(name) {
            None => Ok(None),
            Some(v) => v
                .trim()
                .parse()
                .map(Some)
                .map_err(|_| ArrayJobError::NotANumber {
                    var: name,
                    value: v,
                }),
        }
    };
    // A range `first..=last` by `step`: the task's place and the range's size.
    let stepped = |id: i64, first: i64, step: Option<i64>, last: Option<i64>| {
        let step = step.filter(|s| *s > 0).unwrap_or(1);
        let index = (id - first).div_euclid(step);
        let on_grid = (id - first).rem_euclid(step) == 0;
        (
            if on_grid { index } else { -1 },
            last.map(|l| (l - first).div_euclid(step) + 1),
        )
    };
    if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
        let first = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let (index, _) = stepped(id, first, num("SLURM_ARRAY_TASK_STEP")?, None);
        return Ok(Place {
            scheduler: "Slurm",
            index,
            count: num("SLURM_ARRAY_TASK_COUNT")?,
        });
    }
    if let Some(id) = num("SGE_TASK_ID")? {
        let first = num("SGE_TASK_FIRST")?.unwrap_or(1);
        let (index, count) = stepped(id, first, num("SGE_TASK_STEPSIZE")?, num("SGE_TASK_LAST")?);
        return Ok(Place {
            scheduler: "Grid Engine",
            index,
            count,
        });
    }
    if let Some(id) = num("LSB_JOBINDEX")?.filter(|i| *i > 0) {
        let (index, count) = stepped(id, 1, num("LSB_JOBINDEX_STEP")?, num("LSB_JOBINDEX_END")?);
        return Ok(Place {
            scheduler: "LSF",
            index,
            count,
        });
    }
    for (name, scheduler) in [
        ("PBS_ARRAY_INDEX", "PBS"),
        ("JOB_COMPLETION_INDEX", "Kubernetes"),
        ("AWS_BATCH_JOB_ARRAY_INDEX", "AWS Batch"),
    ] {
        if let Some(index) = num(name)? {
            return Ok(Place {
                scheduler,
                index,
                count: None,
            });
        }
    }
    Err(ArrayJobError::NotInArrayJob(
        "SLURM_ARRAY_TASK_ID, SGE_TASK_ID, LSB_JOBINDEX, PBS_ARRAY_INDEX, JOB_COMPLETION_INDEX, AWS_BATCH_JOB_ARRAY_INDEX"
            .into(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| {
            vars.iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn each_scheduler_names_its_task() {
        // `sbatch --array=0-3`, the third task.
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(array_shard(None, env(&slurm)), Ok((3, 4)));
        // `--array=10-40:10`: ids 10, 20, 30, 40.
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "40"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_STEP", "10"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(array_shard(None, env(&stepped)), Ok((4, 4)));
        // `qsub -t 1-9:2`: ids 1, 3, 5, 7, 9.
        let sge = [
            ("SGE_TASK_ID", "5"),
            ("SGE_TASK_FIRST", "1"),
            ("SGE_TASK_LAST", "9"),
            ("SGE_TASK_STEPSIZE", "2"),
        ];
        assert_eq!(array_shard(None, env(&sge)), Ok((3, 5)));
        let lsf = [("LSB_JOBINDEX", "1"), ("LSB_JOBINDEX_END", "6")];
        assert_eq!(array_shard(None, env(&lsf)), Ok((1, 6)));
        let k8s = [("JOB_COMPLETION_INDEX", "7")];
        assert_eq!(array_shard(Some(8), env(&k8s)), Ok((8, 8)));
    }

    #[test]
    fn what_cannot_be_read_is_said() {
        assert!(matches!(
            array_shard(None, env(&[])),
            Err(ArrayJobError::NotInArrayJob(_))
        ));
        assert_eq!(
            array_shard(None, env(&[("PBS_ARRAY_INDEX", "3")])),
            Err(ArrayJobError::NoCount { scheduler: "PBS" })
        );
        assert!(matches!(
            array_shard(Some(3), env(&[("AWS_BATCH_JOB_ARRAY_INDEX", "3")])),
            Err(ArrayJobError::OutOfRange {
                index: 3,
                count: 3,
                ..
            })
        ));
        assert!(matches!(
            array_shard(None, env(&[("SGE_TASK_ID", "x")])),
            Err(ArrayJobError::NotANumber {
                var: "SGE_TASK_ID",
                ..
            })
        ));
        // A Slurm list of ids (`--array=1,5,9`) has no place on a grid: refused, not guessed.
        let list = [
            ("SLURM_ARRAY_TASK_ID", "9"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert!(matches!(
            array_shard(None, env(&list)),
            Err(ArrayJobError::OutOfRange { .. })
        ));
    }
}
