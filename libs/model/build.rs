fn main() {
    rpf_linkage::link_libtorch();
}
