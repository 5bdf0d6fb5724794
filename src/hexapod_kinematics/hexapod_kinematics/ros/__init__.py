"""The ROS plumbing every hexapod node shares (like nav2_util): QoS profiles (``qos``), parameter
declaration (``params``), executors and ``main()`` (``executor``), throttled logging (``log``), the
loop's CDR codec (``cdr``), message <-> numpy conversion (``conversions``), the graph's topics as
a generic client takes them (``topics``: the recorder's and the live view's discovery, QoS
adaptation and raw subscriptions) and private ROS domains for tests and tools (``domain``). The
math of the packages never imports from here except ``cdr``, which is plain bytes (no ROS
import)."""
