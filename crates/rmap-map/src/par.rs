//! Parallel work on distinct elements of one slice.
//!
//! A store update touches many independent parts of a structure (the blocks of a hash
//! table, the bricks of an octree) that live in one `Vec`. Splitting the slice at the
//! jobs' median index, recursively, hands each rayon task a disjoint `&mut` part — no
//! locks, no `unsafe`, and the same result for any number of threads.

/// Below this many jobs a task runs them itself rather than splitting further.
const SEQUENTIAL_JOBS: usize = 64;

/// Run `work(&mut items[job.0], job)` for every job, in parallel on the current rayon
/// pool. `jobs` must be sorted by index with no index repeated or out of bounds (a job
/// breaking that is skipped). Returns the results in job order.
pub(crate) fn for_each_disjoint<T, J, R>(
    items: &mut [T],
    jobs: &[(usize, J)],
    work: &(impl Fn(&mut T, &J) -> R + Sync),
) -> Vec<R>
where
    T: Send,
    J: Sync,
    R: Send,
{
    let mut out = Vec::with_capacity(jobs.len());
    run(items, 0, jobs, work, &mut out);
    out
}

fn run<T: Send, J: Sync, R: Send>(
    items: &mut [T],
    base: usize,
    jobs: &[(usize, J)],
    work: &(impl Fn(&mut T, &J) -> R + Sync),
    out: &mut Vec<R>,
) {
    if jobs.len() <= SEQUENTIAL_JOBS || rayon::current_num_threads() == 1 {
        for (i, job) in jobs {
            if let Some(item) = i.checked_sub(base).and_then(|k| items.get_mut(k)) {
                out.push(work(item, job));
            }
        }
        return;
    }
    let mid = jobs.len() / 2;
    let split = jobs[mid].0.saturating_sub(base).min(items.len());
    let (left_items, right_items) = items.split_at_mut(split);
    let (left_jobs, right_jobs) = jobs.split_at(mid);
    let mut right_out = Vec::with_capacity(right_jobs.len());
    rayon::join(
        || run(left_items, base, left_jobs, work, out),
        || run(right_items, base + split, right_jobs, work, &mut right_out),
    );
    out.append(&mut right_out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_job_sees_its_own_element_whatever_the_thread_count() {
        let jobs: Vec<(usize, u64)> = (0..5000).map(|i| (i * 3 + 1, i as u64)).collect();
        let run_with = |threads| {
            let mut items = vec![0u64; 15_010];
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let out = pool.install(|| {
                for_each_disjoint(&mut items, &jobs, &|x: &mut u64, j: &u64| {
                    *x += j + 1;
                    *j * 2
                })
            });
            (items, out)
        };
        let (items, out) = run_with(1);
        assert_eq!(out, jobs.iter().map(|j| j.1 * 2).collect::<Vec<_>>());
        for (i, j) in &jobs {
            assert_eq!(items[*i], j + 1);
        }
        assert_eq!(items.iter().filter(|&&x| x != 0).count(), jobs.len());
        assert_eq!(run_with(2), (items.clone(), out.clone()));
        assert_eq!(run_with(3), (items, out));
    }

    #[test]
    fn out_of_bounds_jobs_are_skipped() {
        let mut items = vec![0u8; 4];
        let out = for_each_disjoint(&mut items, &[(1, ()), (9, ())], &|x: &mut u8, _: &()| {
            *x = 1;
        });
        assert_eq!(out.len(), 1);
        assert_eq!(items, [0, 1, 0, 0]);
    }
}
