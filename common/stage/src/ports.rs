//! Topics opened with their limits: inputs that keep the newest frame and count the skipped ones,
//! outputs that wake their subscribers.

use std::cell::Cell;
use std::fmt::Debug;
use std::mem::MaybeUninit;

use anyhow::{Context, anyhow};
use armpose_messages::Topic;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

/// Opens (or creates) a topic's publish-subscribe service with the topic's limits.
macro_rules! open_topic {
    ($builder:expr, $topic:expr, $name:expr) => {
        $builder
            .enable_safe_overflow(true)
            .max_publishers($topic.max_publishers)
            .max_subscribers($topic.max_subscribers)
            .subscriber_max_buffer_size($topic.buffer)
            .history_size($topic.history)
            .subscriber_max_borrowed_samples($topic.borrowed.max(2))
            .open_or_create()
            .map_err(|e| {
                anyhow!(
                    "opening topic {} (created by another process with other limits or another \
                     message type?): {e:?}",
                    $name.as_str()
                )
            })
    };
}

/// A subscriber on an opened topic, with the topic's buffer (the sized and the slice services are
/// different types with the same builder calls).
macro_rules! subscribe {
    ($svc:expr, $topic:expr, $name:expr) => {
        $svc.subscriber_builder()
            .buffer_size($topic.buffer)
            .create()
            .map_err(|e| anyhow!("subscribing to {}: {e:?}", $name.as_str()))
    };
}

/// A process's iceoryx2 node and the pipeline namespace it works in.
pub struct Ports {
    pub(crate) node: Node<ipc::Service>,
    namespace: String,
}

/// Removes what dead processes (killed, crashed) left in shared memory, so that their
/// successors can take their place. Returns how many dead nodes were cleaned up.
pub fn cleanup_dead_nodes() -> usize {
    let mut cleaned = 0;
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            match view.try_remove_stale_resources() {
                Ok(_) => cleaned += 1,
                Err(e) => tracing::debug!("cleaning up a dead node: {e:?}"),
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}

impl Ports {
    /// Creates this process's node (named `name`) in `namespace`, after cleaning up dead nodes.
    pub fn new(name: &str, namespace: &str) -> anyhow::Result<Ports> {
        // iceoryx2's own log: errors only, unless IOX2_LOG_LEVEL says otherwise.
        set_log_level_from_env_or(LogLevel::Error);
        let n = cleanup_dead_nodes();
        if n > 0 {
            tracing::info!("cleaned up the shared memory of {n} dead process(es)");
        }
        let node_name = NodeName::new(name).map_err(|e| anyhow!("node name {name:?}: {e:?}"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("creating the iceoryx2 node {name}: {e:?}{}", access_hint()))?;
        Ok(Ports {
            node,
            namespace: namespace.to_string(),
        })
    }

    /// The namespace of the topics.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    fn service_name(&self, topic: &Topic) -> anyhow::Result<ServiceName> {
        let name = topic.service_name(&self.namespace);
        ServiceName::new(&name).map_err(|e| anyhow!("service name {name:?}: {e:?}"))
    }

    /// The topic's event service, with its name for error messages.
    fn event(
        &self,
        topic: &Topic,
    ) -> anyhow::Result<(
        ServiceName,
        iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    )> {
        let name = self.service_name(topic)?;
        let event = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(topic.max_publishers + 2)
            .max_listeners(topic.max_subscribers + 2)
            .open_or_create()
            .map_err(|e| anyhow!("opening the event service {}: {e:?}", name.as_str()))?;
        Ok((name, event))
    }

    /// The listener that wakes a subscriber of `topic`.
    fn listener_for(&self, topic: &Topic) -> anyhow::Result<Listener<ipc::Service>> {
        let (name, event) = self.event(topic)?;
        event
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("listening on {}: {e:?}", name.as_str()))
    }

    /// The notifier with which a publisher of `topic` wakes its subscribers.
    fn notifier_for(&self, topic: &Topic) -> anyhow::Result<Notifier<ipc::Service>> {
        let (name, event) = self.event(topic)?;
        event
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("notifying on {}: {e:?}", name.as_str()))
    }

    /// Subscribes to a fixed-size topic.
    pub fn input<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
        seq: fn(&T) -> (u64, u64),
    ) -> anyhow::Result<Input<T>> {
        let name = self.service_name(&topic)?;
        let svc = open_topic!(
            self.node.service_builder(&name).publish_subscribe::<T>(),
            topic,
            name
        )?;
        let subscriber = subscribe!(svc, topic, name)?;
        let listener = self.listener_for(&topic)?;
        Ok(Input {
            topic,
            subscriber,
            listener,
            seq,
            tracker: SeqTracker::default(),
        })
    }

    /// Subscribes to a slice topic with a user header.
    pub fn slice_input<
        T: Debug + ZeroCopySend + Copy + 'static,
        H: Debug + ZeroCopySend + 'static,
    >(
        &self,
        topic: Topic,
        seq: fn(&H) -> (u64, u64),
    ) -> anyhow::Result<SliceInput<T, H>> {
        let name = self.service_name(&topic)?;
        let svc = open_topic!(
            self.node
                .service_builder(&name)
                .publish_subscribe::<[T]>()
                .user_header::<H>(),
            topic,
            name
        )?;
        let subscriber = subscribe!(svc, topic, name)?;
        let listener = self.listener_for(&topic)?;
        Ok(SliceInput {
            topic,
            subscriber,
            listener,
            seq,
            tracker: SeqTracker::default(),
        })
    }

    /// Publishes on a fixed-size topic.
    pub fn output<T: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: Topic,
    ) -> anyhow::Result<Output<T>> {
        let name = self.service_name(&topic)?;
        let svc = open_topic!(
            self.node.service_builder(&name).publish_subscribe::<T>(),
            topic,
            name
        )?;
        let publisher = svc
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| anyhow!("publishing on {}: {e:?}", name.as_str()))?;
        let notifier = self.notifier_for(&topic)?;
        Ok(Output {
            topic,
            publisher,
            notifier,
        })
    }

    /// Publishes on a slice topic with a user header, with room for `max_len` elements at first;
    /// a larger message grows the publisher's shared memory (to the next power of two).
    pub fn slice_output<
        T: Debug + ZeroCopySend + Copy + 'static,
        H: Debug + ZeroCopySend + Default + 'static,
    >(
        &self,
        topic: Topic,
        max_len: usize,
    ) -> anyhow::Result<SliceOutput<T, H>> {
        let name = self.service_name(&topic)?;
        let svc = open_topic!(
            self.node
                .service_builder(&name)
                .publish_subscribe::<[T]>()
                .user_header::<H>(),
            topic,
            name
        )?;
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(max_len.max(1))
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| anyhow!("publishing on {}: {e:?}", name.as_str()))?;
        let notifier = self.notifier_for(&topic)?;
        Ok(SliceOutput {
            topic,
            publisher,
            notifier,
        })
    }
}

/// Counts received frames and, from gaps in their sequence numbers less what the upstream stages
/// skipped themselves, the frames this input skipped.
#[derive(Debug, Default)]
struct SeqTracker {
    last: Cell<Option<(u64, u64)>>,
    received: Cell<u64>,
    skipped: Cell<u64>,
}

impl SeqTracker {
    /// True when `seq` is the frame seen last (a source sending a frame again): not processed twice.
    fn is_repeat(&self, seq: u64) -> bool {
        self.last.get().is_some_and(|(last, _)| last == seq)
    }

    /// Sees a frame: its sequence number and the upstream stages' skip total it carries.
    fn see(&self, (seq, upstream): (u64, u64)) {
        if let Some((last, last_up)) = self.last.get() {
            if seq > last + 1 {
                let gap = seq - last - 1;
                let theirs = upstream.saturating_sub(last_up);
                self.skipped
                    .set(self.skipped.get() + gap.saturating_sub(theirs));
            } else if seq < last {
                tracing::info!("sequence restarted at {seq} (was {last}): the upstream restarted");
            }
        }
        self.last.set(Some((seq, upstream)));
        self.received.set(self.received.get() + 1);
    }
}

/// A subscription to a fixed-size topic, with its wake-up listener.
pub struct Input<T: Debug + ZeroCopySend + Copy + 'static> {
    topic: Topic,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    seq: fn(&T) -> (u64, u64),
    tracker: SeqTracker,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Input<T> {
    /// The listener that wakes this input (attached by [`Ports::run`]).
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// The newest sample, dropping older buffered ones (they count as skipped); `None` also when
    /// it repeats the frame seen last.
    pub fn newest(&self) -> anyhow::Result<Option<Sample<ipc::Service, T, ()>>> {
        let mut newest: Option<Sample<ipc::Service, T, ()>> = None;
        // Older samples are dropped unprocessed: the gap in sequence numbers counts them.
        while let Some(s) = self.receive_one()? {
            newest = Some(s);
        }
        if let Some(s) = &newest {
            let key = (self.seq)(s.payload());
            if self.tracker.is_repeat(key.0) {
                return Ok(None);
            }
            self.tracker.see(key);
        }
        Ok(newest)
    }

    /// Every buffered sample, oldest first (for streams that are all used, like encoder readings).
    pub fn drain(&self, mut f: impl FnMut(&T)) -> anyhow::Result<usize> {
        let mut n = 0;
        while let Some(s) = self.receive_one()? {
            self.tracker.see((self.seq)(s.payload()));
            f(s.payload());
            n += 1;
        }
        Ok(n)
    }

    fn receive_one(&self) -> anyhow::Result<Option<Sample<ipc::Service, T, ()>>> {
        self.subscriber
            .receive()
            .map_err(|e| anyhow!("receiving from {}: {e:?}", self.topic.name))
    }

    /// Frames received and frames skipped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.tracker.received.get(), self.tracker.skipped.get())
    }
}

/// A subscription to a slice topic with a user header, with its wake-up listener.
pub struct SliceInput<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + 'static> {
    topic: Topic,
    subscriber: Subscriber<ipc::Service, [T], H>,
    listener: Listener<ipc::Service>,
    seq: fn(&H) -> (u64, u64),
    tracker: SeqTracker,
}

impl<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + 'static> SliceInput<T, H> {
    /// The listener that wakes this input.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// The newest sample, dropping older buffered ones (they count as skipped).
    pub fn newest(&self) -> anyhow::Result<Option<Sample<ipc::Service, [T], H>>> {
        let mut newest = None;
        loop {
            let s = self
                .subscriber
                .receive()
                .map_err(|e| anyhow!("receiving from {}: {e:?}", self.topic.name))?;
            match s {
                Some(s) => newest = Some(s),
                None => break,
            }
        }
        if let Some(s) = &newest {
            let key = (self.seq)(s.user_header());
            if self.tracker.is_repeat(key.0) {
                return Ok(None);
            }
            self.tracker.see(key);
        }
        Ok(newest)
    }

    /// Every buffered sample, oldest first (for an input matched to another by sequence
    /// number, where the newest alone may be a frame too far).
    pub fn drain(&self, mut f: impl FnMut(&H, &[T])) -> anyhow::Result<usize> {
        let mut n = 0;
        while let Some(s) = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("receiving from {}: {e:?}", self.topic.name))?
        {
            self.tracker.see((self.seq)(s.user_header()));
            f(s.user_header(), s.payload());
            n += 1;
        }
        Ok(n)
    }

    /// Frames received and frames skipped so far.
    pub fn counts(&self) -> (u64, u64) {
        (self.tracker.received.get(), self.tracker.skipped.get())
    }
}

/// A publisher on a fixed-size topic that wakes the topic's subscribers.
pub struct Output<T: Debug + ZeroCopySend + Copy + 'static> {
    topic: Topic,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Output<T> {
    /// Publishes `value` and wakes the subscribers.
    pub fn send(&self, value: &T) -> anyhow::Result<()> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loaning a sample on {}: {e:?}", self.topic.name))?;
        let sample = sample.write_payload(*value);
        sample
            .send()
            .map_err(|e| anyhow!("sending on {}: {e:?}", self.topic.name))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("notifying on {}: {e:?}", self.topic.name))?;
        Ok(())
    }
}

/// A publisher on a slice topic that wakes the topic's subscribers.
pub struct SliceOutput<
    T: Debug + ZeroCopySend + Copy + 'static,
    H: Debug + ZeroCopySend + Default + 'static,
> {
    topic: Topic,
    publisher: Publisher<ipc::Service, [T], H>,
    notifier: Notifier<ipc::Service>,
}

impl<T: Debug + ZeroCopySend + Copy + 'static, H: Debug + ZeroCopySend + Default + 'static>
    SliceOutput<T, H>
{
    /// Publishes `header` with `len` elements made by `element(i)`, written straight into shared
    /// memory, and wakes the subscribers. `stamp` edits the header after the payload is written,
    /// just before the send (the place for a publish time).
    pub fn send_from_fn(
        &self,
        header: H,
        len: usize,
        element: impl FnMut(usize) -> T,
        stamp: impl FnOnce(&mut H),
    ) -> anyhow::Result<()> {
        let sample = self.loan(len)?;
        let mut sample = sample.write_from_fn(element);
        let h = sample.user_header_mut();
        *h = header;
        stamp(h);
        self.publish(sample)
    }

    fn loan(
        &self,
        len: usize,
    ) -> anyhow::Result<
        iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, [MaybeUninit<T>], H>,
    > {
        self.publisher
            .loan_slice_uninit(len)
            .map_err(|e| anyhow!("loaning a sample on {}: {e:?}", self.topic.name))
    }

    fn publish(
        &self,
        sample: iceoryx2::sample_mut::SampleMut<ipc::Service, [T], H>,
    ) -> anyhow::Result<()> {
        sample
            .send()
            .map_err(|e| anyhow!("sending on {}: {e:?}", self.topic.name))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("notifying on {}: {e:?}", self.topic.name))?;
        Ok(())
    }

    /// Publishes `header` with a copy of `data` (one copy, into shared memory) and wakes the
    /// subscribers; `stamp` edits the header after the copy, just before the send.
    pub fn send_copy(
        &self,
        header: H,
        data: &[T],
        stamp: impl FnOnce(&mut H),
    ) -> anyhow::Result<()> {
        let sample = self.loan(data.len())?;
        let mut sample = sample.write_from_slice(data);
        let h = sample.user_header_mut();
        *h = header;
        stamp(h);
        self.publish(sample).context("publishing a frame")
    }
}

/// Why a node may not be created: iceoryx2's folder belongs to another user (its files are
/// private to the user whose pipeline made them), or cannot be written.
fn access_hint() -> String {
    use std::os::unix::fs::MetadataExt;
    // iceoryx2's default root folder.
    let root = std::path::Path::new("/tmp/iceoryx2");
    let Ok(meta) = std::fs::metadata(root) else {
        return String::new();
    };
    let me = nix::unistd::geteuid().as_raw();
    if meta.uid() != me {
        return format!(
            " ({} belongs to user {}, not to this user {me}: a pipeline's shared memory is \
             private to the user who runs it; run this as that user)",
            root.display(),
            meta.uid()
        );
    }
    if nix::unistd::access(root, nix::unistd::AccessFlags::W_OK).is_err() {
        return format!(" ({} is not writable by this user)", root.display());
    }
    String::new()
}

#[cfg(test)]
mod tests {
    use super::SeqTracker;

    #[test]
    fn gaps_count_as_skipped_unless_the_upstream_skipped_them() {
        let t = SeqTracker::default();
        t.see((0, 0));
        t.see((1, 0));
        t.see((4, 0)); // 2 and 3 lost here
        assert_eq!(t.skipped.get(), 2);
        t.see((7, 2)); // 5 and 6 skipped upstream
        assert_eq!(t.skipped.get(), 2);
        t.see((9, 2)); // 8 lost here
        assert_eq!(t.skipped.get(), 3);
        t.see((0, 0)); // the source restarted
        assert_eq!(t.skipped.get(), 3);
        assert_eq!(t.received.get(), 6);
    }
}
