// mojito.safe_pickle's machine in C++: the opcode scan (src/common/pickle_scan) over a bytes object with the GIL
// released, and `unpickle`, the restricted pickle machine that then runs the stream in place of CPython's
// unpickler. The machine builds Python objects, so it is written here against the C API (pybind11 handles own
// every reference) rather than in src/. Its rules (numpy's globals built here, never called; waiting dtypes and
// arrays; what BUILD, SETITEM, APPEND and ADDITEMS may change; the bounds) are stated once, in safe_pickle.py's
// module docstring; the opcodes' meaning is CPython's (Lib/pickle.py, Modules/_pickle.c).
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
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

/// A refusal: raised to Python as the caller's error type with this message.
struct Refusal {
  std::string message;
};

/// A malformed stream (not a refusal): raised as ValueError, which the caller reports as a malformed pickle.
[[noreturn]] void malformed(const std::string& message) { throw py::value_error(message); }

py::object steal(PyObject* p) {
  if (p == nullptr) throw py::error_already_set();
  return py::reinterpret_steal<py::object>(p);
}

std::string repr_of(py::handle x) { return py::str(steal(PyObject_Repr(x.ptr()))); }

std::string type_name(py::handle x) { return Py_TYPE(x.ptr())->tp_name; }

/// A value from the stream, briefly, for a message (never a deep or huge repr).
std::string show(py::handle x) {
  PyObject* p = x.ptr();
  auto small_int = [](PyObject* v) {
    if (!PyLong_CheckExact(v)) return false;
    int overflow = 0;
    PyLong_AsLongLongAndOverflow(v, &overflow);
    return overflow == 0;
  };
  if (PyUnicode_CheckExact(p) || PyBytes_CheckExact(p)) {
    const Py_ssize_t n = PyUnicode_CheckExact(p) ? PyUnicode_GET_LENGTH(p) : PyBytes_GET_SIZE(p);
    return repr_of(n > 40 ? steal(PySequence_GetSlice(p, 0, 40)) : py::reinterpret_borrow<py::object>(x));
  }
  if (PyBool_Check(p) || PyFloat_CheckExact(p) || p == Py_None || small_int(p)) return repr_of(x);
  if (PyTuple_CheckExact(p) && PyTuple_GET_SIZE(p) <= 32) {
    bool ints = true;
    for (Py_ssize_t i = 0; i < PyTuple_GET_SIZE(p); ++i) ints = ints && small_int(PyTuple_GET_ITEM(p, i));
    if (ints) return repr_of(x);
  }
  std::string out = std::string("a ") + type_name(x);
  if (PyTuple_CheckExact(p) || PyList_CheckExact(p))
    out += " of length " + std::to_string(PyTuple_CheckExact(p) ? PyTuple_GET_SIZE(p) : PyList_GET_SIZE(p));
  return out;
}

/// numpy's globals, which the machine builds itself. kNdarray is only ever `_reconstruct`'s first argument.
enum Builder : std::int32_t { kPlain = 0, kDtype, kNdarray, kReconstruct, kScalar, kFrombuffer, kBytes };

/// A stack or memo slot: the object, the nesting depth of tuples in it, and a tag: a Builder (> 0), or a pending
/// numpy object (< 0: index -1 - tag of `pending_`).
struct Entry {
  py::object obj;
  std::uint32_t depth = 0;
  std::int32_t tag = kPlain;
};

/// A dtype this load built: what its scalars and arrays need.
struct DtypeInfo {
  py::object dtype;
  py::object scalar_type;  // dtype.type
  py::object native;       // dtype in native byte order (what numpy's array BUILD makes)
  char kind = 0;
  Py_ssize_t itemsize = 0;
  bool object = false;
  bool swapped = false;  // not in native byte order
};

/// A numpy object waiting for its BUILD state: a dtype (its descr) or an array; the memo slots it was put in.
struct Pending {
  bool dtype = false;
  std::string descr;
  bool done = false;
  std::vector<std::size_t> memo;
};

constexpr Py_ssize_t kMaxNdim = 32;             // numpy 1's limit
constexpr long long kMaxStr = 1LL << 20;        // characters of a 'U' element, bytes of an 'S' element
const char* const kNdarrayCall = "refusing to call numpy.ndarray (numpy pickles arrays through _reconstruct)";
const char* const kPendingUse = "a numpy array or dtype is used before its BUILD state (or inside itself)";

class Machine {
 public:
  Machine(std::string_view data, py::dict table, long long max_bytes, std::uint32_t max_depth)
      : data_(data), table_(std::move(table)), limit_(max_bytes), left_(max_bytes),
        max_depth_(max_depth) {
    const py::module_ np = py::module_::import("numpy");
    np_dtype_ = np.attr("dtype");
    np_ndarray_ = np.attr("ndarray");
    np_generic_ = np.attr("generic");
    np_empty_ = np.attr("empty");
    np_fromiter_ = np.attr("fromiter");
    for (auto item : table_)  // (types and functions are refused as BUILD targets by their kind)
      if (!is_type_or_function(item.second.ptr())) globals_.push_back(item.second.ptr());
    stack_.reserve(256);
    memo_.reserve(std::min<std::size_t>(data.size() / 16, 1 << 16));
  }

  py::object run() {
    std::size_t i = 0;
    const std::size_t n = data_.size();
    while (i < n) {
      const auto code = static_cast<unsigned char>(data_[i]);
      ++i;
      switch (code) {
        case 0x80:  // PROTO
          if (static_cast<unsigned char>(byte(i)) > 5) malformed("unsupported pickle protocol");
          i += 1;
          break;
        case 0x95:  // FRAME: the stream is in memory, frames need no reading
          i += 8;
          break;
        case '.': {  // STOP
          Entry top = pop();
          if (waiting(top))
            throw Refusal{"a numpy array or dtype never got its BUILD state"};
          return std::move(top.obj);
        }
        case '(':
          marks_.push_back(stack_.size());
          break;
        case '0':  // POP (a mark, if one is on top)
          if (!marks_.empty() && marks_.back() == stack_.size())
            marks_.pop_back();
          else
            pop();
          break;
        case '1':  // POP_MARK
          stack_.resize(pop_mark());
          break;
        case '2':  // DUP
          if (stack_.size() <= fence()) malformed("unpickling stack underflow");
          plain(stack_.back());  // (a waiting object has one stack slot: the one its BUILD completes)
          stack_.push_back(stack_.back());
          break;
        case 'N':
          push(py::none());
          break;
        case 0x88:
          push(py::bool_(true));
          break;
        case 0x89:
          push(py::bool_(false));
          break;
        case 'J':
          push(steal(PyLong_FromLong(static_cast<std::int32_t>(little(i, 4)))));
          i += 4;
          break;
        case 'K':
          push(steal(PyLong_FromLong(static_cast<long>(little(i, 1)))));
          i += 1;
          break;
        case 'M':
          push(steal(PyLong_FromLong(static_cast<long>(little(i, 2)))));
          i += 2;
          break;
        case 0x8a:  // LONG1
        case 0x8b:  // LONG4
          push(long_from_bytes(counted(i, code == 0x8a ? 1 : 4)));
          break;
        case 'G': {  // BINFLOAT, big-endian
          std::uint64_t bits = 0;
          for (std::size_t k = 0; k < 8; ++k) bits = (bits << 8) | static_cast<unsigned char>(byte(i + k));
          double v = 0;
          std::memcpy(&v, &bits, 8);
          push(steal(PyFloat_FromDouble(v)));
          i += 8;
          break;
        }
        case 0x8c:  // SHORT_BINUNICODE
        case 'X':   // BINUNICODE
        case 0x8d: {  // BINUNICODE8
          const std::string_view s = counted(i, code == 0x8c ? 1 : code == 'X' ? 4 : 8);
          push(steal(PyUnicode_DecodeUTF8(s.data(), static_cast<Py_ssize_t>(s.size()), "surrogatepass")));
          break;
        }
        case 'C':     // SHORT_BINBYTES
        case 'B':     // BINBYTES
        case 0x8e:    // BINBYTES8
        case 0x96: {  // BYTEARRAY8
          const std::string_view s = counted(i, code == 'C' ? 1 : code == 'B' ? 4 : 8);
          const auto size = static_cast<Py_ssize_t>(s.size());
          push(steal(code == 0x96 ? PyByteArray_FromStringAndSize(s.data(), size)
                                  : PyBytes_FromStringAndSize(s.data(), size)));
          break;
        }
        case 'U':    // SHORT_BINSTRING (Python 2's str, read as ASCII text as CPython does)
        case 'T': {  // BINSTRING
          const std::string_view s = counted(i, code == 'U' ? 1 : 4);
          push(steal(PyUnicode_DecodeASCII(s.data(), static_cast<Py_ssize_t>(s.size()), "strict")));
          break;
        }
        case 'I':  // INT ("00" and "01" are False and True)
        case 'L': {  // LONG
          std::string s(line(i));
          if (code == 'I' && (s == "00" || s == "01")) {
            push(py::bool_(s == "01"));
            break;
          }
          if (code == 'L' && !s.empty() && s.back() == 'L') s.pop_back();
          push(steal(PyLong_FromString(s.c_str(), nullptr, 10)));
          break;
        }
        case 'F': {  // FLOAT
          const std::string s(line(i));
          char* end = nullptr;
          const double v = PyOS_string_to_double(s.c_str(), &end, PyExc_OverflowError);
          if (v == -1.0 && PyErr_Occurred()) throw py::error_already_set();
          if (end == nullptr || *end != '\0') malformed("could not convert string to float");
          push(steal(PyFloat_FromDouble(v)));
          break;
        }
        case 'S': {  // STRING: a quoted, escaped Python 2 str, read as ASCII text
          const std::string_view s = line(i);
          if (s.size() < 2 || s.front() != s.back() || (s.front() != '\'' && s.front() != '"'))
            malformed("the STRING opcode argument must be quoted");
          const py::object raw = steal(PyBytes_DecodeEscape(s.data() + 1, static_cast<Py_ssize_t>(s.size() - 2),
                                                            nullptr, 0, nullptr));
          push(steal(PyUnicode_FromEncodedObject(raw.ptr(), "ascii", "strict")));
          break;
        }
        case 'V': {  // UNICODE
          const std::string_view s = line(i);
          push(steal(PyUnicode_DecodeRawUnicodeEscape(s.data(), static_cast<Py_ssize_t>(s.size()), nullptr)));
          break;
        }
        case ')':
          push(steal(PyTuple_New(0)), 1);
          break;
        case 0x85:
        case 0x86:
        case 0x87:
          tuple(stack_.size() - static_cast<std::size_t>(code - 0x84), code - 0x84);
          break;
        case 't': {
          const std::size_t k = pop_mark();
          tuple(k, stack_.size() - k);
          break;
        }
        case ']':
          push(steal(PyList_New(0)));
          break;
        case 'l': {  // LIST
          const std::size_t k = pop_mark();
          py::object list = steal(PyList_New(0));
          append_to(list, k);
          push(std::move(list));
          break;
        }
        case '}':
          push(steal(PyDict_New()));
          break;
        case 'd': {  // DICT
          const std::size_t k = pop_mark();
          py::object dict = steal(PyDict_New());
          set_items(dict, k);
          push(std::move(dict));
          break;
        }
        case 0x8f:
          push(steal(PySet_New(nullptr)));
          break;
        case 0x91: {  // FROZENSET
          const std::size_t k = pop_mark();
          py::object items = take_list(k);
          push(steal(PyFrozenSet_New(items.ptr())));
          break;
        }
        case 'a': {  // APPEND
          if (stack_.size() < fence() + 2) malformed("unpickling stack underflow");
          append_to(stack_[stack_.size() - 2].obj, stack_.size() - 1);
          break;
        }
        case 'e': {  // APPENDS
          const std::size_t k = target_mark();
          append_to(stack_[k - 1].obj, k);
          break;
        }
        case 's': {  // SETITEM
          if (stack_.size() < fence() + 3) malformed("unpickling stack underflow");
          set_items(stack_[stack_.size() - 3].obj, stack_.size() - 2);
          break;
        }
        case 'u': {  // SETITEMS
          const std::size_t k = target_mark();
          set_items(stack_[k - 1].obj, k);
          break;
        }
        case 0x90: {  // ADDITEMS
          const std::size_t k = target_mark();
          add_items(stack_[k - 1].obj, k);
          break;
        }
        case 'c':  // GLOBAL
          push_global_named(i);
          break;
        case 0x93: {  // STACK_GLOBAL
          Entry name = pop();
          Entry module = pop();
          if (!PyUnicode_CheckExact(module.obj.ptr()) || !PyUnicode_CheckExact(name.obj.ptr()))
            malformed("STACK_GLOBAL requires str");
          push_global(module.obj, name.obj);
          break;
        }
        case 'R': {  // REDUCE
          Entry args = pop();
          Entry callable = pop();
          plain(args);
          push_call(callable, args.obj);
          break;
        }
        case 0x81:    // NEWOBJ
        case 0x92: {  // NEWOBJ_EX
          Entry kwargs;
          if (code == 0x92) kwargs = pop();
          Entry args = pop();
          Entry cls = pop();
          plain(cls);
          plain(args);
          plain(kwargs);
          if (cls.tag == kNdarray) throw Refusal{kNdarrayCall};
          if (cls.tag != kPlain || !PyType_Check(cls.obj.ptr())) malformed("NEWOBJ class argument isn't a type object");
          if (!PyTuple_Check(args.obj.ptr())) malformed("NEWOBJ args argument must be a tuple");
          if (code == 0x92 && !PyDict_Check(kwargs.obj.ptr())) malformed("NEWOBJ_EX kwargs argument must be a dict");
          auto* type = reinterpret_cast<PyTypeObject*>(cls.obj.ptr());
          if (type->tp_new == nullptr) malformed("NEWOBJ class argument has NULL tp_new");
          push(steal(type->tp_new(type, args.obj.ptr(), code == 0x92 ? kwargs.obj.ptr() : nullptr)));
          break;
        }
        case 'i': {  // INST: a class named inline, its arguments above the mark
          py::object args = take_tuple(pop_mark());
          push_global_named(i);
          Entry cls = pop();
          instantiate(cls, args);
          break;
        }
        case 'o': {  // OBJ: the class, then its arguments, above the mark
          const std::size_t k = pop_mark();
          if (k >= stack_.size()) malformed("unpickling stack underflow");
          Entry cls = std::move(stack_[k]);
          py::object args = take_tuple(k + 1);
          stack_.pop_back();
          instantiate(cls, args);
          break;
        }
        case 'b':
          build();
          break;
        case 'p':  // PUT
          memo_put(decimal(line(i)));
          break;
        case 'q':
          memo_put(little(i, 1));
          i += 1;
          break;
        case 'r':
          memo_put(little(i, 4));
          i += 4;
          break;
        case 0x94:  // MEMOIZE: the next index, as CPython counts them
          memo_put(memo_len_);
          break;
        case 'g':
          memo_get(decimal(line(i)));
          break;
        case 'h':
          memo_get(little(i, 1));
          i += 1;
          break;
        case 'j':
          memo_get(little(i, 4));
          i += 4;
          break;
        default:  // the scan refused every other opcode
          malformed("unexpected opcode " + std::to_string(code));
      }
    }
    malformed("pickle data was truncated");
  }

 private:
  // -- reading the stream (the scan has checked every length; these check again, cheaply) --
  char byte(std::size_t at) const {
    if (at >= data_.size()) malformed("pickle data was truncated");
    return data_[at];
  }
  std::uint64_t little(std::size_t at, std::size_t width) const {
    if (at + width > data_.size()) malformed("pickle data was truncated");
    std::uint64_t v = 0;
    for (std::size_t k = width; k > 0; --k) v = (v << 8) | static_cast<unsigned char>(data_[at + k - 1]);
    return v;
  }
  std::string_view span(std::size_t at, std::size_t len) const {
    if (at > data_.size() || len > data_.size() - at) malformed("pickle data was truncated");
    return data_.substr(at, len);
  }
  /// The data of an opcode whose argument is a `width`-byte length, then that many bytes; `at` moves past it.
  std::string_view counted(std::size_t& at, std::size_t width) const {
    const std::size_t len = little(at, width);
    const std::string_view s = span(at + width, len);
    at += width + len;
    return s;
  }
  std::string_view line(std::size_t& at) const {
    const std::size_t end = data_.find('\n', at);
    if (end == std::string_view::npos) malformed("pickle data was truncated");
    const std::string_view s = data_.substr(at, end - at);
    at = end + 1;
    return s;
  }
  static std::size_t decimal(std::string_view s) {
    std::size_t v = 0;
    for (char c : s) {
      if (c < '0' || c > '9' || v > (SIZE_MAX - 9) / 10) malformed("a memo index is not a decimal number");
      v = v * 10 + static_cast<std::size_t>(c - '0');
    }
    if (s.empty()) malformed("a memo index is not a decimal number");
    return v;
  }
  static py::object long_from_bytes(std::string_view s) {
    if (s.size() <= 8) {
      std::uint64_t v = 0;
      for (std::size_t k = s.size(); k > 0; --k) v = (v << 8) | static_cast<unsigned char>(s[k - 1]);
      if (!s.empty() && (static_cast<unsigned char>(s.back()) & 0x80) && s.size() < 8) v |= ~0ULL << (8 * s.size());
      return steal(PyLong_FromLongLong(static_cast<long long>(v)));
    }
    const py::bytes raw(s.data(), s.size());
    return py::reinterpret_borrow<py::object>(reinterpret_cast<PyObject*>(&PyLong_Type))
        .attr("from_bytes")(raw, "little", py::arg("signed") = true);
  }

  // -- the stack --
  std::size_t fence() const { return marks_.empty() ? 0 : marks_.back(); }
  void push(py::object obj, std::uint32_t depth = 0, std::int32_t tag = kPlain) {
    stack_.push_back(Entry{std::move(obj), depth, tag});
  }
  Entry pop() {
    if (stack_.size() <= fence()) malformed("unpickling stack underflow");
    Entry e = std::move(stack_.back());
    stack_.pop_back();
    return e;
  }
  std::size_t pop_mark() {
    if (marks_.empty()) malformed("could not find MARK");
    const std::size_t k = marks_.back();
    marks_.pop_back();
    return k;
  }
  /// The mark of APPENDS, SETITEMS and ADDITEMS, whose target is the slot below it (above the mark before).
  std::size_t target_mark() {
    const std::size_t k = pop_mark();
    if (k == 0 || k <= fence()) malformed("unpickling stack underflow");
    return k;
  }
  /// Whether a slot holds a numpy object still waiting for its BUILD state.
  bool waiting(const Entry& e) const { return e.tag < 0 && !pending_[-1 - e.tag].done; }
  /// A slot whose object goes into a container or a call: never a waiting numpy object.
  void plain(const Entry& e) const {
    if (waiting(e)) throw Refusal{kPendingUse};
  }
  /// The objects of the slots from `k` to the top, as a new tuple, each checked; the slots are popped.
  py::object take_tuple(std::size_t k, std::uint32_t* depth = nullptr) {
    if (k > stack_.size() || k < fence()) malformed("unpickling stack underflow");
    const std::size_t n = stack_.size() - k;
    py::object t = steal(PyTuple_New(static_cast<Py_ssize_t>(n)));
    std::uint32_t deepest = 0;
    for (std::size_t j = 0; j < n; ++j) {
      Entry& e = stack_[k + j];
      plain(e);
      deepest = e.depth > deepest ? e.depth : deepest;
      PyTuple_SET_ITEM(t.ptr(), static_cast<Py_ssize_t>(j), e.obj.release().ptr());
    }
    stack_.resize(k);
    if (depth != nullptr) *depth = deepest + 1;
    return t;
  }
  py::object take_list(std::size_t k) {
    if (k > stack_.size() || k < fence()) malformed("unpickling stack underflow");
    const std::size_t n = stack_.size() - k;
    py::object list = steal(PyList_New(static_cast<Py_ssize_t>(n)));
    for (std::size_t j = 0; j < n; ++j) {
      Entry& e = stack_[k + j];
      plain(e);
      PyList_SET_ITEM(list.ptr(), static_cast<Py_ssize_t>(j), e.obj.release().ptr());
    }
    stack_.resize(k);
    return list;
  }
  void tuple(std::size_t k, std::size_t n) {
    if (stack_.size() < n || stack_.size() - n < fence()) malformed("unpickling stack underflow");
    std::uint32_t depth = 0;
    py::object t = take_tuple(k, &depth);
    if (depth > max_depth_)
      throw Refusal{"tuples nested deeper than " + std::to_string(max_depth_) + " levels (hashing one recurses in C)"};
    push(std::move(t), depth);
  }

  // -- containers: only dicts, lists and sets change (their subclasses through their own methods) --
  void append_to(const py::object& list, std::size_t k) {
    PyObject* l = list.ptr();
    if (!PyList_Check(l)) throw Refusal{"APPEND to " + show(list) + ", not a list"};
    if (PyList_CheckExact(l)) {
      for (std::size_t j = k; j < stack_.size(); ++j) {
        plain(stack_[j]);
        if (PyList_Append(l, stack_[j].obj.ptr()) < 0) throw py::error_already_set();
      }
      stack_.resize(k);
    } else {  // as CPython: the subclass's extend
      py::object items = take_list(k);
      list.attr("extend")(items);
    }
  }
  void set_items(const py::object& dict, std::size_t k) {
    PyObject* d = dict.ptr();
    if (!PyDict_Check(d)) throw Refusal{"SETITEM on " + show(dict) + ", not a dict"};
    if ((stack_.size() - k) % 2 != 0) malformed("odd number of items for SETITEMS");
    const bool exact = PyDict_CheckExact(d);
    for (std::size_t j = k; j < stack_.size(); j += 2) {
      plain(stack_[j]);
      plain(stack_[j + 1]);
      if ((exact ? PyDict_SetItem(d, stack_[j].obj.ptr(), stack_[j + 1].obj.ptr())
                 : PyObject_SetItem(d, stack_[j].obj.ptr(), stack_[j + 1].obj.ptr())) < 0)
        throw py::error_already_set();
    }
    stack_.resize(k);
  }
  void add_items(const py::object& set, std::size_t k) {
    PyObject* s = set.ptr();
    if (!PySet_Check(s)) throw Refusal{"ADDITEMS to " + show(set) + ", not a set"};
    const bool exact = PySet_CheckExact(s);
    for (std::size_t j = k; j < stack_.size(); ++j) {
      plain(stack_[j]);
      if (exact) {
        if (PySet_Add(s, stack_[j].obj.ptr()) < 0) throw py::error_already_set();
      } else {
        set.attr("add")(stack_[j].obj);
      }
    }
    stack_.resize(k);
  }

  // -- the memo: a vector while indices are dense (as every pickler writes them), a map for the others, so
  // its size is bounded by the opcodes that fill it (CPython's C unpickler, before gh-115952, sized its table
  // by the largest index) --
  Entry* memo_slot(std::size_t index) {
    if (index < memo_.size()) return &memo_[index];
    const auto found = sparse_.find(index);
    return found == sparse_.end() ? nullptr : &found->second;
  }
  void memo_put(std::size_t index) {
    if (stack_.size() <= fence()) malformed("unpickling stack underflow");
    const Entry& top = stack_.back();
    if (Entry* slot = memo_slot(index)) {
      *slot = top;
    } else if (index == memo_.size()) {
      memo_.push_back(top);
      ++memo_len_;
      while (!sparse_.empty()) {  // (sparse entries the vector now reaches move into it)
        const auto next = sparse_.find(memo_.size());
        if (next == sparse_.end()) break;
        memo_.push_back(std::move(next->second));
        sparse_.erase(next);
      }
    } else {
      sparse_.emplace(index, top);
      ++memo_len_;
    }
    if (top.tag < 0) pending_[-1 - top.tag].memo.push_back(index);
  }
  void memo_get(std::size_t index) {
    const Entry* slot = memo_slot(index);
    if (slot == nullptr) malformed("Memo value not found at index " + std::to_string(index));
    plain(*slot);  // (a waiting object has one stack slot: the one its BUILD completes)
    stack_.push_back(*slot);
  }

  // -- globals and calls --
  void push_global(const py::object& module, const py::object& name) {
    const std::string m = py::str(module);
    const std::string n = py::str(name);
    const bool core = m == "numpy.core.multiarray" || m == "numpy._core.multiarray";
    Builder b = kPlain;
    if (m == "numpy" && n == "dtype") b = kDtype;
    else if (m == "numpy" && n == "ndarray") b = kNdarray;
    else if (core && n == "_reconstruct") b = kReconstruct;
    else if (core && n == "scalar") b = kScalar;
    else if ((m == "numpy.core.numeric" || m == "numpy._core.numeric") && n == "_frombuffer") b = kFrombuffer;
    else if ((m == "_codecs" && n == "encode") || ((m == "builtins" || m == "__builtin__") && n == "bytes")) b = kBytes;
    if (b != kPlain) {
      push(b == kDtype ? np_dtype_ : b == kNdarray ? np_ndarray_ : py::none(), 0, b);
      return;
    }
    const py::object key = py::make_tuple(module, name);
    PyObject* found = PyDict_GetItemWithError(table_.ptr(), key.ptr());
    if (found == nullptr) {
      if (PyErr_Occurred()) throw py::error_already_set();
      throw Refusal{"refusing to construct " + m + "." + n +
                    " (a pickle is code; only what these files hold is allowed)"};
    }
    push(py::reinterpret_borrow<py::object>(found));
  }

  /// GLOBAL and INST: the module and the name on two lines from `at` (UTF-8, as CPython reads them).
  void push_global_named(std::size_t& at) {
    const auto text = [](std::string_view s) {
      return steal(PyUnicode_DecodeUTF8(s.data(), static_cast<Py_ssize_t>(s.size()), "strict"));
    };
    const py::object module = text(line(at));
    push_global(module, text(line(at)));
  }

  void push_call(const Entry& callable, const py::object& args) {
    plain(callable);
    if (callable.tag <= kPlain) {  // (a completed numpy object included: it is no builder)
      if (!PyTuple_Check(args.ptr())) malformed("REDUCE arguments must be a tuple");
      py::object out = steal(PyObject_Call(callable.obj.ptr(), args.ptr(), nullptr));
      const std::uint32_t depth = PyTuple_Check(out.ptr()) ? 1 : 0;
      push(std::move(out), depth);
      return;
    }
    if (!PyTuple_CheckExact(args.ptr())) malformed("REDUCE arguments must be a tuple");
    const Py_ssize_t n = PyTuple_GET_SIZE(args.ptr());
    auto arg = [&](Py_ssize_t k) { return py::reinterpret_borrow<py::object>(PyTuple_GET_ITEM(args.ptr(), k)); };
    switch (callable.tag) {
      case kDtype: {
        if (!(n == 3 && PyUnicode_CheckExact(arg(0).ptr()) && PyBool_Check(arg(1).ptr()) && PyBool_Check(arg(2).ptr())))
          throw Refusal{"numpy.dtype arguments " + show(args) + " are not (descr, align, copy)"};
        push_pending(Pending{true, py::str(arg(0)), false, {}});
        return;
      }
      case kNdarray:
        throw Refusal{kNdarrayCall};
      case kReconstruct:
        if (n < 1 || arg(0).ptr() != np_ndarray_.ptr())
          throw Refusal{"numpy _reconstruct of " + (n < 1 ? std::string("nothing") : show(arg(0))) +
                        ", not of numpy.ndarray"};
        push_pending(Pending{false, {}, false, {}});
        return;
      case kScalar:
        push(scalar(args));
        return;
      case kFrombuffer: {
        if (n != 4) malformed("_frombuffer takes 4 arguments");
        const DtypeInfo* info = built(arg(1));
        const py::object order = arg(3);
        const bool c = PyUnicode_CheckExact(order.ptr()) && PyUnicode_CompareWithASCIIString(order.ptr(), "C") == 0;
        const bool f = PyUnicode_CheckExact(order.ptr()) && PyUnicode_CompareWithASCIIString(order.ptr(), "F") == 0;
        if (info->object || !(c || f))
          throw Refusal{"numpy _frombuffer of dtype " + std::string(py::str(info->dtype)) + " in order " + show(order)};
        push(array(arg(0), *info, arg(2), f));
        return;
      }
      case kBytes: {
        if (n == 0) {
          push(steal(PyBytes_FromStringAndSize(nullptr, 0)));
          return;
        }
        const bool latin = n == 2 && PyUnicode_CheckExact(arg(1).ptr()) &&
                           (PyUnicode_CompareWithASCIIString(arg(1).ptr(), "latin1") == 0 ||
                            PyUnicode_CompareWithASCIIString(arg(1).ptr(), "latin-1") == 0);
        if (!latin || !PyUnicode_CheckExact(arg(0).ptr()))
          throw Refusal{"_codecs.encode and bytes are allowed only as (str, 'latin1') and ()"};
        push(steal(PyUnicode_AsLatin1String(arg(0).ptr())));
        return;
      }
      default:
        malformed("unknown builder");
    }
  }

  /// INST and OBJ, as CPython instantiates: `cls.__new__(cls)` for a class without arguments, else a call.
  void instantiate(const Entry& cls, const py::object& args) {
    PyObject* c = cls.obj.ptr();
    if (cls.tag == kPlain && PyTuple_GET_SIZE(args.ptr()) == 0 && PyType_Check(c) &&
        !py::hasattr(cls.obj, "__getinitargs__")) {
      push(cls.obj.attr("__new__")(cls.obj));
      return;
    }
    push_call(cls, args);
  }

  void push_pending(Pending p) {
    pending_.push_back(std::move(p));
    push(py::none(), 0, -static_cast<std::int32_t>(pending_.size()));
  }

  // -- BUILD --
  static PyTypeObject* as_type(const py::object& t) { return reinterpret_cast<PyTypeObject*>(t.ptr()); }
  static bool is_type_or_function(PyObject* p) {
    return PyType_Check(p) || PyFunction_Check(p) || PyCFunction_Check(p) || PyMethod_Check(p);
  }
  bool is_global(PyObject* p) const {
    if (is_type_or_function(p)) return true;
    for (PyObject* g : globals_)
      if (g == p) return true;
    return false;
  }

  void build() {
    Entry state = pop();
    plain(state);
    if (stack_.size() <= fence()) malformed("unpickling stack underflow");
    Entry& target = stack_.back();
    if (target.tag < 0) {
      Pending& p = pending_[-1 - target.tag];
      if (p.done) throw Refusal{std::string("a numpy ") + (p.dtype ? "dtype" : "array") + " got BUILD state twice"};
      py::object value = p.dtype ? dtype_from(p.descr, state.obj) : array_from(state.obj);
      p.done = true;
      const std::int32_t tag = target.tag;
      target.obj = value;
      for (std::size_t m : p.memo)
        if (Entry* slot = memo_slot(m); slot != nullptr && slot->tag == tag) slot->obj = value;
      return;
    }
    PyObject* inst = target.obj.ptr();
    if (target.tag != kPlain || is_global(inst))
      throw Refusal{"BUILD aimed at " + show(target.obj) + ", a global: a pickle may not change what later loads use"};
    if (PyObject_TypeCheck(inst, as_type(np_ndarray_)) || PyObject_TypeCheck(inst, as_type(np_generic_)) ||
        PyObject_TypeCheck(inst, as_type(np_dtype_)))
      throw Refusal{"BUILD state given to a numpy array or scalar that takes none"};
    PyObject* setstate = PyObject_GetAttr(inst, setstate_name_.ptr());
    if (setstate != nullptr) {
      const py::object f = steal(setstate);
      steal(PyObject_CallOneArg(f.ptr(), state.obj.ptr()));
      return;
    }
    if (!PyErr_ExceptionMatches(PyExc_AttributeError)) throw py::error_already_set();
    PyErr_Clear();
    py::object dict_state = state.obj;
    py::object slot_state = py::none();
    if (PyTuple_Check(state.obj.ptr()) && PyTuple_GET_SIZE(state.obj.ptr()) == 2) {
      dict_state = py::reinterpret_borrow<py::object>(PyTuple_GET_ITEM(state.obj.ptr(), 0));
      slot_state = py::reinterpret_borrow<py::object>(PyTuple_GET_ITEM(state.obj.ptr(), 1));
    }
    if (!dict_state.is_none()) {
      if (!PyDict_Check(dict_state.ptr())) malformed("state is not a dictionary");
      const py::object d = target.obj.attr("__dict__");
      for (auto item : py::reinterpret_borrow<py::dict>(dict_state)) {
        py::object key = py::reinterpret_borrow<py::object>(item.first);
        if (PyUnicode_CheckExact(key.ptr())) {
          PyObject* k = key.release().ptr();
          PyUnicode_InternInPlace(&k);
          key = steal(k);
        }
        if (PyObject_SetItem(d.ptr(), key.ptr(), item.second.ptr()) < 0) throw py::error_already_set();
      }
    }
    if (!slot_state.is_none()) {
      if (!PyDict_Check(slot_state.ptr())) malformed("slot state is not a dictionary");
      for (auto item : py::reinterpret_borrow<py::dict>(slot_state))
        if (PyObject_SetAttr(inst, item.first.ptr(), item.second.ptr()) < 0) throw py::error_already_set();
    }
  }

  // -- numpy --
  void charge(long long nbytes) {
    left_ -= nbytes;
    if (left_ < 0) throw Refusal{"its numpy arrays would hold more than " + std::to_string(limit_) + " bytes"};
  }

  /// The dtype info of `x`, a dtype this load built (completed by its BUILD), or a refusal.
  const DtypeInfo* built(const py::object& x) {
    if (last_ != nullptr && last_->dtype.ptr() == x.ptr()) return last_;
    for (const DtypeInfo& d : dtypes_)
      if (d.dtype.ptr() == x.ptr()) return last_ = &d;
    throw Refusal{"expected a numpy dtype with its BUILD state, got " + show(x)};
  }

  /// numpy's `dtype.__reduce__` state (3, order, None, None, None, elsize, alignment, flags) for `descr`, from
  /// a closed set: bool, (u)int8-64, float16-64, complex64/128, fixed-length str and bytes, object.
  py::object dtype_from(const std::string& descr, const py::object& state) {
    PyObject* s = state.ptr();
    const bool shape = PyTuple_CheckExact(s) && PyTuple_GET_SIZE(s) == 8 && PyLong_CheckExact(PyTuple_GET_ITEM(s, 0)) &&
                       PyLong_AsLong(PyTuple_GET_ITEM(s, 0)) == 3 && PyTuple_GET_ITEM(s, 2) == Py_None &&
                       PyTuple_GET_ITEM(s, 3) == Py_None && PyTuple_GET_ITEM(s, 4) == Py_None;
    if (PyErr_Occurred()) PyErr_Clear();  // (a huge version number: not 3)
    if (!shape) throw Refusal{"numpy dtype state " + show(state) + " is not (3, order, None, None, None, ...)"};
    static const char* const numeric[] = {"b1", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8",
                                          "f2", "f4", "f8", "c8", "c16"};
    bool known = descr == "O8";
    for (const char* d : numeric) known = known || descr == d;
    long long want = -1;
    const std::string digits = descr.size() > 1 ? descr.substr(1) : "";
    if (!known) {
      bool text = (descr[0] == 'U' || descr[0] == 'S') && !digits.empty() && digits.size() < 8;
      for (char c : digits) text = text && c >= '0' && c <= '9';
      const long long count = text ? std::stoll(digits) : 0;
      if (!text || count <= 0 || count > kMaxStr)
        throw Refusal{"refusing numpy dtype " + show(py::str(descr)) +
                      " (not bool, int, float, complex, str, bytes or object)"};
      want = count * (descr[0] == 'U' ? 4 : 1);
    }
    const bool one_order = descr == "b1" || descr == "i1" || descr == "u1" || descr == "O8" || descr[0] == 'S';
    PyObject* order = PyTuple_GET_ITEM(s, 1);
    PyObject* elsize = PyTuple_GET_ITEM(s, 5);
    bool ok_order = PyUnicode_CheckExact(order);
    std::string o = ok_order ? std::string(py::str(order)) : "";
    ok_order = ok_order && (one_order ? o == "|" : (o == "<" || o == ">"));
    int overflow = 0;
    const long long size = PyLong_CheckExact(elsize) ? PyLong_AsLongLongAndOverflow(elsize, &overflow) : 0;
    if (!ok_order || !PyLong_CheckExact(elsize) || overflow != 0 || size != want)
      throw Refusal{"numpy dtype " + descr + " with byte order " + show(py::reinterpret_borrow<py::object>(order)) +
                    " and size " + show(py::reinterpret_borrow<py::object>(elsize))};
    py::object dt = np_dtype_(py::str(o + descr));
    DtypeInfo info;
    info.dtype = dt;
    info.scalar_type = dt.attr("type");
    info.native = dt.attr("newbyteorder")("=");
    info.kind = std::string(py::str(dt.attr("kind")))[0];
    info.itemsize = dt.attr("itemsize").cast<Py_ssize_t>();
    info.object = dt.attr("hasobject").cast<bool>();
    info.swapped = !dt.attr("isnative").cast<bool>();
    dtypes_.push_back(std::move(info));
    last_ = nullptr;  // (the vector may have moved)
    return dt;
  }

  /// The number of elements of `shape`, a tuple of at most 32 sizes in 0..max_bytes.
  Py_ssize_t count(const py::object& shape) {
    PyObject* s = shape.ptr();
    bool ok = PyTuple_CheckExact(s) && PyTuple_GET_SIZE(s) <= kMaxNdim;
    long long total = 1;
    bool over = false;
    for (Py_ssize_t k = 0; ok && k < PyTuple_GET_SIZE(s); ++k) {
      PyObject* d = PyTuple_GET_ITEM(s, k);
      int overflow = 0;
      const long long v = PyLong_CheckExact(d) ? PyLong_AsLongLongAndOverflow(d, &overflow) : -1;
      ok = PyLong_CheckExact(d) && overflow == 0 && v >= 0 && v <= limit_;
      if (ok && v == 0) total = 0;
      if (ok && total != 0 && !over) {
        over = v > limit_ / total;
        total *= over ? 1 : v;
      }
    }
    if (!ok)
      throw Refusal{"numpy array shape " + show(shape) + " is not a tuple of at most " + std::to_string(kMaxNdim) +
                    " sizes in 0.." +
                    std::to_string(limit_)};
    if (over && total != 0)
      throw Refusal{"numpy array shape " + show(shape) + " holds more than " + std::to_string(limit_) + " elements"};
    return static_cast<Py_ssize_t>(total);
  }

  /// An array of `shape` and the numeric (or text) `info`, of the bytes `data` in C or Fortran order.
  py::object array(const py::object& data, const DtypeInfo& info, const py::object& shape, bool fortran) {
    const Py_ssize_t n = count(shape);
    PyObject* d = data.ptr();
    const Py_ssize_t nbytes = n * info.itemsize;
    const bool bytes = PyBytes_CheckExact(d) || PyByteArray_CheckExact(d);
    const Py_ssize_t have = PyBytes_CheckExact(d)       ? PyBytes_GET_SIZE(d)
                            : PyByteArray_CheckExact(d) ? PyByteArray_GET_SIZE(d)
                                                        : -1;
    if (!bytes || have != nbytes)
      throw Refusal{"numpy array data is " + show(data) + ", not the " + std::to_string(nbytes) + " bytes of shape " +
                    repr_of(shape) + " and dtype " + std::string(py::str(info.dtype))};
    charge(nbytes);
    py::object out = fortran && PyTuple_GET_SIZE(shape.ptr()) > 1
                         ? np_empty_(shape, info.dtype, py::arg("order") = "F")
                         : np_empty_(shape, info.dtype);
    Py_buffer view;
    if (PyObject_GetBuffer(out.ptr(), &view, PyBUF_WRITABLE | PyBUF_ANY_CONTIGUOUS) < 0) throw py::error_already_set();
    if (view.len == nbytes && nbytes > 0)
      std::memcpy(view.buf, PyBytes_CheckExact(d) ? PyBytes_AS_STRING(d) : PyByteArray_AS_STRING(d),
                  static_cast<std::size_t>(nbytes));
    const bool same = view.len == nbytes;
    PyBuffer_Release(&view);
    if (!same) malformed("numpy made an array of another size");
    return out;
  }

  /// `_reconstruct`'s array from its BUILD state (1, shape, dtype, fortran, data): numeric in native byte order
  /// (as numpy's own BUILD makes it), or an object array of one object per element.
  py::object array_from(const py::object& state) {
    PyObject* s = state.ptr();
    if (!(PyTuple_CheckExact(s) && PyTuple_GET_SIZE(s) == 5 && PyLong_CheckExact(PyTuple_GET_ITEM(s, 0)) &&
          PyLong_AsLong(PyTuple_GET_ITEM(s, 0)) == 1)) {
      PyErr_Clear();
      throw Refusal{"numpy array state " + show(state) + " is not (1, shape, dtype, fortran, data)"};
    }
    auto item = [&](Py_ssize_t k) { return py::reinterpret_borrow<py::object>(PyTuple_GET_ITEM(s, k)); };
    const py::object shape = item(1);
    const DtypeInfo& info = *built(item(2));
    const py::object fortran = item(3);
    const py::object data = item(4);
    if (!PyBool_Check(fortran.ptr())) throw Refusal{"numpy array state has the Fortran flag " + show(fortran)};
    const bool f = fortran.ptr() == Py_True;
    if (!info.object) {
      py::object out = array(data, info, shape, f);
      return info.swapped ? out.attr("astype")(info.native) : out;
    }
    const Py_ssize_t n = count(shape);
    if (!PyList_CheckExact(data.ptr()) || PyList_GET_SIZE(data.ptr()) != n)
      throw Refusal{"an object array state does not hold one object per element (shape " + show(shape) + ", " +
                    show(data) + ")"};
    charge(8LL * n);
    if (n == 0) return np_empty_(shape, py::str("O"), py::arg("order") = f ? "F" : "C");
    std::uint32_t depth = 1;
    for (Py_ssize_t k = 0; k < n; ++k) {
      const auto found = object_arrays_.find(PyList_GET_ITEM(data.ptr(), k));
      if (found != object_arrays_.end() && found->second.second + 1 > depth) depth = found->second.second + 1;
    }
    if (depth > max_depth_)
      throw Refusal{"object arrays nested deeper than " + std::to_string(max_depth_) + " levels"};
    const py::tuple items = py::tuple(data);  // (a copy: the list may change after)
    py::object flat = np_fromiter_(items, py::str("O"), py::arg("count") = n);
    py::object out = flat.attr("reshape")(shape).attr("copy")(py::arg("order") = f ? "F" : "C");
    object_arrays_.emplace(out.ptr(), std::make_pair(out, depth));
    return out;
  }

  /// `scalar(dtype, bytes)`: the numpy scalar; an integer or float one as its type of the decoded value (bit
  /// for bit; a NaN, whose payload a conversion could change, through numpy).
  py::object scalar(const py::object& args) {
    const Py_ssize_t n = PyTuple_GET_SIZE(args.ptr());
    if (n < 1) malformed("scalar takes a dtype");
    const DtypeInfo& info = *built(py::reinterpret_borrow<py::object>(PyTuple_GET_ITEM(args.ptr(), 0)));
    PyObject* data = n >= 2 ? PyTuple_GET_ITEM(args.ptr(), 1) : nullptr;
    if (info.object || n != 2 || !PyBytes_CheckExact(data) || PyBytes_GET_SIZE(data) != info.itemsize) {
      const py::object given = steal(PyTuple_GetSlice(args.ptr(), 1, n));
      throw Refusal{"numpy scalar of dtype " + std::string(py::str(info.dtype)) + " from " + show(given) + ", not " +
                    std::to_string(info.itemsize) + " bytes"};
    }
    charge(info.itemsize);
    const auto* raw = reinterpret_cast<const unsigned char*>(PyBytes_AS_STRING(data));
    const auto size = static_cast<std::size_t>(info.itemsize);
    unsigned char buf[8] = {0};
    const bool fast = info.kind == 'f' ? size == 4 || size == 8 : (info.kind == 'i' || info.kind == 'u') && size <= 8;
    if (fast) {
      for (std::size_t k = 0; k < size; ++k) buf[k] = raw[info.swapped ? size - 1 - k : k];
      py::object value;
      if (info.kind == 'f') {
        double v = 0;
        if (size == 8) {
          std::memcpy(&v, buf, 8);
        } else {
          float f = 0;
          std::memcpy(&f, buf, 4);
          v = f;
        }
        if (!std::isnan(v)) value = steal(PyFloat_FromDouble(v));
      } else {
        std::uint64_t u = 0;
        std::memcpy(&u, buf, size);
        if (info.kind == 'u') {
          value = steal(PyLong_FromUnsignedLongLong(u));
        } else {
          if (size < 8 && (u >> (8 * size - 1)) != 0) u |= ~0ULL << (8 * size);
          value = steal(PyLong_FromLongLong(static_cast<long long>(u)));
        }
      }
      if (value) return steal(PyObject_CallOneArg(info.scalar_type.ptr(), value.ptr()));
    }
    // any other kind (and a NaN): a 0-d array over the bytes, whose one element numpy gives
    const py::object zero_d = np_ndarray_(py::tuple(), info.dtype, py::reinterpret_borrow<py::object>(data));
    return steal(PyObject_GetItem(zero_d.ptr(), py::tuple().ptr()));
  }

  std::string_view data_;
  py::dict table_;
  long long limit_;
  long long left_;
  std::uint32_t max_depth_;
  py::object np_dtype_, np_ndarray_, np_generic_, np_empty_, np_fromiter_;
  py::str setstate_name_{"__setstate__"};
  std::vector<PyObject*> globals_;  // the table's values (held by table_)
  std::vector<Entry> stack_;
  std::vector<std::size_t> marks_;
  std::vector<Entry> memo_;
  std::unordered_map<std::size_t, Entry> sparse_;
  std::size_t memo_len_ = 0;  // filled memo slots
  std::vector<Pending> pending_;
  std::vector<DtypeInfo> dtypes_;
  const DtypeInfo* last_ = nullptr;
  std::unordered_map<PyObject*, std::pair<py::object, std::uint32_t>> object_arrays_;  // -> (held, depth)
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
      "unpickle",
      [](const py::bytes& data, py::dict table, py::type error, long long max_bytes, std::uint32_t max_depth) {
        char* buffer = nullptr;
        Py_ssize_t size = 0;
        if (PyBytes_AsStringAndSize(data.ptr(), &buffer, &size) < 0) throw py::error_already_set();
        const std::string_view view(buffer, static_cast<std::size_t>(size));
        std::optional<std::string> problem;
        {
          const py::gil_scoped_release release;
          problem = mojito::pickle::scan(view);
        }
        try {
          if (problem) throw Refusal{*problem};
          return Machine(view, std::move(table), max_bytes, max_depth).run();
        } catch (const Refusal& r) {
          PyErr_SetString(error.ptr(), r.message.c_str());
          throw py::error_already_set();
        }
      },
      py::arg("data"), py::arg("table"), py::arg("error"), py::arg("max_bytes"), py::arg("max_depth"),
      "The object the pickle `data` builds, run by mojito's restricted machine (rules in mojito.safe_pickle): "
      "globals from `table` ((module, name) -> object) and numpy's, built by the machine itself. Raises `error` "
      "for what it refuses, ValueError (or the error of a call) for a malformed stream.");
}

}  // namespace mojito::bind
