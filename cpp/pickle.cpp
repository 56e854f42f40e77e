// Bindings of mojito.safe_pickle's two passes in C++: the opcode scan (src/common/pickle_scan) over a bytes
// object with the GIL released, and `swap_stubs`, the loader's pass that swaps each stub in the unpickled
// object graph for its numpy value. That pass is made of Python objects only, so it is written here against
// the C API (with pybind11 handles owning every reference) rather than in src/; its rules are the loader's,
// stated once in safe_pickle.py's `_Loader.load`.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include "bindings.hpp"
#include "common/pickle_scan.hpp"

namespace py = pybind11;

namespace {

/// str, bytes, bytearray, int, float, complex, bool, None: what holds no object a pass must look into.
bool is_plain_leaf(PyObject* v) {
  return v == Py_None || PyUnicode_CheckExact(v) || PyLong_CheckExact(v) || PyFloat_CheckExact(v) ||
         PyBool_Check(v) || PyBytes_CheckExact(v) || PyByteArray_CheckExact(v) || PyComplex_CheckExact(v);
}

/// One level of C recursion, counted against Python's recursion limit (RecursionError past it).
class RecursionGuard {
 public:
  RecursionGuard() {
    if (Py_EnterRecursiveCall(" while swapping the stubs of an unpickled object")) throw py::error_already_set();
  }
  ~RecursionGuard() { Py_LeaveRecursiveCall(); }
  RecursionGuard(const RecursionGuard&) = delete;
  RecursionGuard& operator=(const RecursionGuard&) = delete;
};

/// The swap pass over one unpickled object graph. Lists, dicts and the __slots__ / __dict__ of the classes
/// in `layouts` (type -> (slot names, has a __dict__)) are changed in place, exact tuples rebuilt when an
/// item changed; a stub (an instance of `stub` or of a subclass) becomes its `value`, or, for an object array's stub (its `objects` set), `stub.finish(items)`
/// of its objects swapped in turn. Every visited object is held until the pass ends, so no address is
/// reused meanwhile; a stub reached again while its objects are being swapped is a cycle and is refused.
class StubSwap {
 public:
  StubSwap(py::handle stub, py::dict layouts, py::tuple leaves, py::handle error, Py_ssize_t max_depth)
      : stub_(reinterpret_cast<PyTypeObject*>(stub.ptr())),
        layouts_(std::move(layouts)),
        leaves_(std::move(leaves)),
        error_(error),
        max_depth_(max_depth) {
    for (py::handle t : leaves_) {
      if (!PyType_Check(t.ptr())) throw py::type_error("swap_stubs: `leaves` holds a non-type");
      leaf_types_.push_back(reinterpret_cast<PyTypeObject*>(t.ptr()));
    }
    seen_.reserve(4096);  // (a metric cache: some 2,000 objects)
    visited_.reserve(4096);
  }

  py::object run(py::handle root) { return is_leaf(root.ptr()) ? py::reinterpret_borrow<py::object>(root) : swap(root, 0); }

 private:
  /// A plain leaf, or an instance of exactly one of `leaves` (numpy's scalar types: they hold no object).
  bool is_leaf(PyObject* v) const {
    if (is_plain_leaf(v)) return true;
    const PyTypeObject* type = Py_TYPE(v);
    for (const PyTypeObject* leaf : leaf_types_)
      if (type == leaf) return true;
    return false;
  }

  [[noreturn]] void refuse(const std::string& message) const {
    PyErr_SetString(error_.ptr(), message.c_str());
    throw py::error_already_set();
  }

  /// An item of a container: itself if a leaf, the value of an exact `stub` that has one at once, else `swap`.
  py::object item(py::handle v, Py_ssize_t depth) {
    if (is_leaf(v.ptr())) return py::reinterpret_borrow<py::object>(v);
    if (Py_TYPE(v.ptr()) == stub_) {
      py::object value = v.attr(value_);
      if (!value.is_none()) return value;
    }
    return swap(v, depth);
  }

  py::object swap(py::handle obj, Py_ssize_t depth) {
    if (auto it = seen_.find(obj.ptr()); it != seen_.end()) {
      if (!it->second) refuse("an object array contains itself");
      return it->second;
    }
    if (depth > max_depth_) refuse("containers nest deeper than " + std::to_string(max_depth_) + " levels");
    const RecursionGuard guard;
    auto self = py::reinterpret_borrow<py::object>(obj);
    visited_.push_back(self);
    seen_[obj.ptr()] = self;  // a cycle back to a tuple being rebuilt finds the old one (refused later)
    if (PyTuple_CheckExact(obj.ptr())) return swap_tuple(obj, depth);
    if (PyObject_TypeCheck(obj.ptr(), stub_)) {
      seen_[obj.ptr()] = py::object();  // being resolved
      py::object value = resolve(obj, depth);
      seen_[obj.ptr()] = value;
      return value;
    }
    if (PyDict_Check(obj.ptr())) swap_dict(obj, depth);
    else if (PyList_Check(obj.ptr())) swap_list(obj, depth);
    PyObject* layout = PyDict_GetItemWithError(layouts_.ptr(), reinterpret_cast<PyObject*>(Py_TYPE(obj.ptr())));
    if (layout == nullptr && PyErr_Occurred()) throw py::error_already_set();
    if (layout != nullptr) swap_attributes(obj, py::reinterpret_borrow<py::tuple>(layout), depth);
    return self;
  }

  py::object swap_tuple(py::handle tuple, Py_ssize_t depth) {
    const Py_ssize_t n = PyTuple_GET_SIZE(tuple.ptr());
    std::vector<py::object> items;
    items.reserve(static_cast<std::size_t>(n));
    bool changed = false;
    for (Py_ssize_t k = 0; k < n; ++k) {
      py::handle v = PyTuple_GET_ITEM(tuple.ptr(), k);
      items.push_back(item(v, depth + 1));
      changed = changed || items.back().ptr() != v.ptr();
    }
    if (!changed) return py::reinterpret_borrow<py::object>(tuple);
    py::tuple out(n);
    for (Py_ssize_t k = 0; k < n; ++k) PyTuple_SET_ITEM(out.ptr(), k, items[static_cast<std::size_t>(k)].release().ptr());
    seen_[tuple.ptr()] = out;
    return std::move(out);
  }

  void swap_dict(py::handle dict, Py_ssize_t depth) {
    std::vector<std::pair<py::object, py::object>> entries;  // a snapshot: setting items runs no code of ours
    entries.reserve(static_cast<std::size_t>(PyDict_Size(dict.ptr())));
    Py_ssize_t pos = 0;
    PyObject *k = nullptr, *v = nullptr;
    while (PyDict_Next(dict.ptr(), &pos, &k, &v))
      entries.emplace_back(py::reinterpret_borrow<py::object>(k), py::reinterpret_borrow<py::object>(v));
    for (const auto& [key, value] : entries) {
      py::object w = item(value, depth + 1);
      if (w.ptr() != value.ptr() && PyObject_SetItem(dict.ptr(), key.ptr(), w.ptr()) < 0) throw py::error_already_set();
    }
  }

  void swap_list(py::handle list, Py_ssize_t depth) {
    const Py_ssize_t n = PyList_GET_SIZE(list.ptr());
    std::vector<py::object> items;
    items.reserve(static_cast<std::size_t>(n));
    for (Py_ssize_t k = 0; k < n; ++k) items.push_back(py::reinterpret_borrow<py::object>(PyList_GET_ITEM(list.ptr(), k)));
    for (Py_ssize_t k = 0; k < n; ++k) {
      const py::object& value = items[static_cast<std::size_t>(k)];
      py::object w = item(value, depth + 1);
      if (w.ptr() != value.ptr() && PySequence_SetItem(list.ptr(), k, w.ptr()) < 0) throw py::error_already_set();
    }
  }

  /// The slots of an allowed class's instance (those it has), then its __dict__ if it is a plain dict.
  void swap_attributes(py::handle obj, const py::tuple& layout, Py_ssize_t depth) {
    for (py::handle name : py::reinterpret_borrow<py::tuple>(layout[0])) {
      PyObject* raw = PyObject_GetAttr(obj.ptr(), name.ptr());
      if (raw == nullptr) {
        if (!PyErr_ExceptionMatches(PyExc_AttributeError)) throw py::error_already_set();
        PyErr_Clear();  // an empty slot
        continue;
      }
      auto v = py::reinterpret_steal<py::object>(raw);
      if (is_leaf(v.ptr())) continue;
      py::object w = swap(v, depth + 1);
      if (w.ptr() != v.ptr() && PyObject_SetAttr(obj.ptr(), name.ptr(), w.ptr()) < 0) throw py::error_already_set();
    }
    if (PyObject_IsTrue(layout[1].ptr()) == 1) {
      py::object dict = obj.attr("__dict__");
      if (PyDict_CheckExact(dict.ptr())) swap_dict(dict, depth);
    }
  }

  py::object resolve(py::handle stub, Py_ssize_t depth) {
    py::object value = stub.attr(value_);
    if (!value.is_none()) return value;
    py::object objects = py::getattr(stub, "objects", py::none());
    if (objects.is_none()) refuse("a numpy dtype or array never got its BUILD state");
    py::list items;
    for (py::handle v : py::reinterpret_borrow<py::tuple>(objects[py::int_(0)]))
      items.append(is_leaf(v.ptr()) ? py::reinterpret_borrow<py::object>(v) : swap(v, depth + 1));
    return stub.attr("finish")(items);
  }

  PyTypeObject* stub_;
  py::dict layouts_;
  py::tuple leaves_;  // (holds the types leaf_types_ points to)
  std::vector<const PyTypeObject*> leaf_types_;
  py::handle error_;
  Py_ssize_t max_depth_;
  py::str value_{"value"};
  std::unordered_map<PyObject*, py::object> seen_;  // visited object -> its result (null: being resolved)
  std::vector<py::object> visited_;
};

}  // namespace

namespace mojito::bind {

void pickle(py::module_& m) {
  m.def(
      "scan_pickle",
      [](const py::bytes& data) -> std::optional<std::string> {
        char* buffer = nullptr;
        Py_ssize_t size = 0;
        if (PyBytes_AsStringAndSize(data.ptr(), &buffer, &size) < 0) throw py::error_already_set();
        const py::gil_scoped_release release;  // a bytes object cannot change, and `data` holds it
        return mojito::pickle::scan(std::string_view(buffer, static_cast<std::size_t>(size)));
      },
      py::arg("data"),
      "What is wrong with the opcodes of the pickle `data` (protocol, unknown or refused opcodes, memo "
      "indices, STOP, truncation), or None: the checks before mojito.safe_pickle runs it.");
  m.def(
      "swap_stubs",
      [](py::handle root, py::type stub, py::dict layouts, py::tuple leaves, py::type error, Py_ssize_t max_depth) {
        return StubSwap(stub, std::move(layouts), std::move(leaves), error, max_depth).run(root);
      },
      py::arg("root"), py::arg("stub"), py::arg("layouts"), py::arg("leaves"), py::arg("error"), py::arg("max_depth"),
      "`root` with each instance of `stub` (or a subclass) in it swapped for its value (mojito.safe_pickle's pass after "
      "unpickling; its rules are stated there); objects of exactly one of the types `leaves` are not looked into. "
      "Raises `error` for a stub without a value, an object array "
      "that contains itself, containers nested deeper than `max_depth`.");
}

}  // namespace mojito::bind
